"""Smoothing of a stream's horizon: a causal, warm-started exponential average.

Shared by ``horizon evaluate`` (its smoothed rows) and the service (each stream's smoothed line), so
both apply the same weights. Numpy only: the service imports it.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: The smoothing alpha of ``horizon evaluate``'s smoothed rows and the service's default. Heavier
#: smoothing (0.05, the pick of the validation drives, whose horizons move little) lost 3-9 AUC points
#: on the report-only drive 0005, whose horizon moves twice as much: the default stays 0.5
#: (docs/results/campaign.md, "The smoother, chosen on validation"). Quiet, fixed mounts gain from less.
DEFAULT_SMOOTHING = 0.5


class SmoothingError(ValueError):
    """A smoothing alpha outside ``(0, 1]`` or a negative frame count."""


def check_alpha(alpha: float) -> float:
    """``alpha`` as a float if it lies in ``(0, 1]`` (1 = no smoothing), else :class:`SmoothingError`."""
    if not (math.isfinite(alpha) and 0.0 < alpha <= 1.0):
        raise SmoothingError(f"smoothing alpha must be in (0, 1] (1 = off), got {alpha}")
    return float(alpha)


def smoothing_weight(alpha: float, seen: int) -> float:
    """Weight of the newest value after ``seen`` earlier ones: ``max(alpha, 1 / (seen + 1))``.

    The warm start makes the average a plain running mean until it is ``1 / alpha`` values long (the
    random-walk Kalman filter started from no knowledge), so no single early frame dominates; for
    ``alpha >= 0.5`` it is the textbook ``s_0 = x_0``, ``s_t = a x_t + (1 - a) s_(t-1)``.
    """
    check_alpha(alpha)
    if seen < 0:
        raise SmoothingError(f"seen must be >= 0, got {seen}")
    return max(alpha, 1.0 / (seen + 1))


def exponential_smoothing(values: npt.ArrayLike, alpha: float = DEFAULT_SMOOTHING) -> FloatArray:
    """Causal, warm-started exponential smoothing along axis 0 (weights of :func:`smoothing_weight`).

    Args:
        values: ``(T, ...)`` per-frame values of one sequence (e.g. ``(T, 2)`` offset and slope).
        alpha: the newest frame's weight once the average is ``1 / alpha`` frames long, in
            ``(0, 1]``; 1 means no smoothing.

    Returns:
        Array of the same shape, float64.
    """
    check_alpha(alpha)
    x = np.asarray(values, dtype=np.float64)
    out = np.empty_like(x)
    for t in range(x.shape[0]):
        w = smoothing_weight(alpha, t)
        out[t] = x[t] if t == 0 else w * x[t] + (1.0 - w) * out[t - 1]
    return out
