"""Training losses (Kluger et al., ICRA 2020, Sec. III-C).

All losses take predictions and targets in the normalised form of :mod:`horizon.geometry`:
``offset = (omega - H/2) / H`` and ``slope = theta`` (radians), any matching shapes.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

# tan(theta) is clamped at |theta| <= pi/2 - this, keeping L_e and its gradient finite.
SLOPE_MARGIN_RAD = 1e-3


class LossError(ValueError):
    """Raised for invalid loss settings (unknown mode, non-positive epochs or aspect)."""


def huber_loss(
    offset: torch.Tensor,
    slope: torch.Tensor,
    true_offset: torch.Tensor,
    true_slope: torch.Tensor,
    delta: float = 1.0,
) -> torch.Tensor:
    """Huber loss (``delta = 1``) on offset plus Huber loss on slope, each averaged over elements."""
    return F.huber_loss(offset, true_offset, delta=delta) + F.huber_loss(
        slope, true_slope, delta=delta
    )


def _border_errors(
    offset: torch.Tensor,
    slope: torch.Tensor,
    true_offset: torch.Tensor,
    true_slope: torch.Tensor,
    aspect: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(du, dv)``: the signed error at the line's centre and its half-spread across the width,
    so the signed errors at the left and right borders are ``du -+ dv`` (slopes clamped so
    ``tan`` and its gradient stay finite)."""
    if not aspect > 0:
        raise LossError(f"aspect (W/H) must be positive, got {aspect}")
    limit = math.pi / 2 - SLOPE_MARGIN_RAD
    tan_pred = torch.tan(slope.clamp(-limit, limit))
    tan_true = torch.tan(true_slope.clamp(-limit, limit))
    return offset - true_offset, 0.5 * aspect * (tan_pred - tan_true)


def max_horizon_error(
    offset: torch.Tensor,
    slope: torch.Tensor,
    true_offset: torch.Tensor,
    true_slope: torch.Tensor,
    aspect: float,
) -> torch.Tensor:
    """Per-sample maximum horizon error ``L_e`` (Eq. 7) in units of the image height.

    The largest vertical distance between the two lines at the left and right borders, over H.
    In normalised units the border y's are ``offset + 1/2 +- (W/2H) tan(theta)``, so with
    ``du = offset - true_offset`` and ``dv = (aspect/2)(tan(slope) - tan(true_slope))`` the error is
    ``max(|du + dv|, |du - dv|) = |du| + |dv|``. It equals
    :func:`horizon.geometry.max_horizon_error` on the same lines.

    Args:
        offset, slope: predictions; true_offset, true_slope: targets (same shape).
        aspect: image width over height, ``W / H``, of the image the lines live in.

    Returns:
        A tensor of the inputs' shape.
    """
    du, dv = _border_errors(offset, slope, true_offset, true_slope, aspect)
    return torch.maximum((du + dv).abs(), (du - dv).abs())


def error_change(
    offset: torch.Tensor,
    slope: torch.Tensor,
    true_offset: torch.Tensor,
    true_slope: torch.Tensor,
    aspect: float,
) -> torch.Tensor:
    """How far the error line moves between consecutive frames, in units of the image height.

    With the signed border errors ``du ± dv`` of :func:`max_horizon_error`, the change from frame
    ``t - 1`` to ``t`` is ``max(|Δ(du + dv)|, |Δ(du - dv)|) = |Δdu| + |Δdv|``: the largest
    movement of the predicted line at either border that the true line did not make. A prediction
    that tracks the truth scores 0 however the camera moves; a constant error scores 0 too, while
    jitter and lag do not. It bounds the step of ``A_TV`` (``|ΔL_e| <= |Δdu| + |Δdv|``).

    Args:
        offset, slope, true_offset, true_slope: ``(B, S)`` clips of ``S >= 2`` frames, time last.
        aspect: image width over height.

    Returns:
        A ``(B, S - 1)`` tensor.
    """
    if offset.dim() != 2 or offset.shape[1] < 2:
        raise LossError(f"error_change needs (B, S >= 2) clips, got shape {tuple(offset.shape)}")
    du, dv = _border_errors(offset, slope, true_offset, true_slope, aspect)
    return (du[:, 1:] - du[:, :-1]).abs() + (dv[:, 1:] - dv[:, :-1]).abs()


class AdaptiveLoss:
    """The paper's adaptive loss: Huber early, blended into ``L_e`` by a cosine schedule.

    ``loss = λ(t) * Huber + (1 - λ(t)) * mean(L_e)`` with ``λ(t) = ½ + ½ cos(π t / T)``, so
    ``λ(0) = 1`` (pure Huber) and ``λ(T) = 0`` (pure ``L_e``); ``t`` is clamped to ``[0, T]``.

    Args:
        total_epochs: ``T``, the schedule length (epochs, or any unit ``t`` is given in).
        aspect: default ``W / H`` of the network input for ``L_e``.
        mode: ``"adaptive"`` or ``"huber"`` (Huber only, the ablation: ``λ = 1`` always).
    """

    MODES = ("adaptive", "huber")

    def __init__(
        self, total_epochs: float, aspect: float = 625 / 190, mode: str = "adaptive"
    ) -> None:
        if not total_epochs > 0:
            raise LossError(f"total_epochs must be positive, got {total_epochs}")
        if mode not in self.MODES:
            raise LossError(f"unknown loss mode {mode!r}; choose one of {self.MODES}")
        if not aspect > 0:
            raise LossError(f"aspect (W/H) must be positive, got {aspect}")
        self.total_epochs = float(total_epochs)
        self.aspect = float(aspect)
        self.mode = mode

    def weight(self, epoch: float) -> float:
        """λ(t), the Huber weight at (fractional) epoch ``t``."""
        if self.mode == "huber":
            return 1.0
        t = min(max(float(epoch), 0.0), self.total_epochs)
        return 0.5 + 0.5 * math.cos(math.pi * t / self.total_epochs)

    def __call__(
        self,
        offset: torch.Tensor,
        slope: torch.Tensor,
        true_offset: torch.Tensor,
        true_slope: torch.Tensor,
        epoch: float,
        aspect: float | None = None,
    ) -> torch.Tensor:
        """The scalar loss at ``epoch``."""
        lam = self.weight(epoch)
        loss = lam * huber_loss(offset, slope, true_offset, true_slope)
        if lam < 1.0:
            err = max_horizon_error(
                offset, slope, true_offset, true_slope, self.aspect if aspect is None else aspect
            )
            loss = loss + (1.0 - lam) * err.mean()
        return loss
