"""Score a stream's results: against ground truth (AUC, MSE, A_TV) or, without it, by steadiness.

Ground truth is a ``labels.jsonl`` in the format of :mod:`horizon.data.labels`; its frames pair with
the stream's frames in order (label ``i`` with source frame ``i``). Errors are the maximum horizon
error ``L_e`` of :func:`horizon.geometry.max_horizon_error`, measured in the label's image (a result
for a differently sized image of the same aspect is resized to it). Frames without a result (dropped,
refused) are left out and counted.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from clients.results import FrameResult, horizon_from_message
from horizon.data.labels import DatasetError, FrameLabel, read_labels, read_labels_file
from horizon.geometry import GeometryError, Horizon, angle_between_deg, max_horizon_error
from horizon.metrics import average_total_variation, horizon_auc, mse, pose_auc


def load_labels(path: str | os.PathLike[str]) -> list[FrameLabel]:
    """Labels from a ``labels.jsonl`` (under any name) or the sequence folder holding one."""
    target = Path(path)
    return read_labels(target) if target.is_dir() else read_labels_file(target)


def _in_label_image(horizon: Horizon, label: FrameLabel) -> Horizon:
    if (horizon.width, horizon.height) == (label.width, label.height):
        return horizon
    if abs(horizon.width / horizon.height - label.width / label.height) > 0.01:
        raise GeometryError(
            f"results are for {horizon.width:g}x{horizon.height:g} images but the labels for "
            f"{label.image} are for {label.width}x{label.height} (a different aspect ratio)"
        )
    return horizon.resize(label.width, label.height)


def _scores(
    errors: Sequence[float], bias: Sequence[tuple[float, float]] | None = None
) -> dict[str, float]:
    out = {
        "auc": horizon_auc(errors),
        "mse": mse(errors),
        "a_tv": average_total_variation([errors]),
        "mean_error": float(np.mean(errors)),
    }
    if bias:
        left, right = np.mean(np.asarray(bias), axis=0)
        out["bias_left"], out["bias_right"] = float(left), float(right)
    return out


def calibrated(result: FrameResult) -> Horizon | None:
    """The frame's calibrated line (None when the stream had calibration off)."""
    line = result.message.get("calibrated")
    return None if line is None else horizon_from_message(line, result.image_size)


def _bias(estimate: Horizon, truth: Horizon) -> tuple[float, float]:
    """Signed border offsets (estimate minus truth, over the height; positive below)."""
    return (
        (estimate.y_left - truth.y_left) / truth.height,
        (estimate.y_right - truth.y_right) / truth.height,
    )


def pair_with_labels(
    results: Sequence[FrameResult], labels: Sequence[FrameLabel]
) -> list[tuple[FrameResult, FrameLabel]]:
    """Answered results with their label (by source frame index)."""
    return [
        (result, labels[result.source_frame])
        for result in results
        if result.ok and 0 <= result.source_frame < len(labels)
    ]


def evaluate(results: Sequence[FrameResult], labels: Sequence[FrameLabel]) -> dict[str, Any]:
    """AUC, MSE, A_TV, mean ``L_e`` and border bias of the raw, smoothed and (when the stream
    had calibration on) calibrated estimates, and pose AUC.

    Returns:
        ``{"frames", "missing", "raw": {...}, "smoothed": {...}, "calibrated"?: {...},
        "pose_auc_smoothed"?}``:
        ``missing`` counts the labelled frames that were sent but got no horizon (dropped or
        refused); the pose AUC (5 degree cut-off, up-vector angle error) is there when the
        results carry ``pose.up``.

    Raises:
        DatasetError: when no result pairs with a label.
    """
    pairs = pair_with_labels(results, labels)
    if not pairs:
        raise DatasetError(
            f"no answered frame pairs with the {len(labels)} labels ({len(results)} results)"
        )
    errors: dict[str, list[float]] = {"raw": [], "smoothed": [], "calibrated": []}
    bias: dict[str, list[tuple[float, float]]] = {name: [] for name in errors}
    pose_errors = []
    for result, label in pairs:
        truth = label.horizon
        lines = {"raw": result.raw, "smoothed": result.smoothed, "calibrated": calibrated(result)}
        for name, line in lines.items():
            if line is not None:
                in_label = _in_label_image(line, label)
                errors[name].append(max_horizon_error(in_label, truth))
                bias[name].append(_bias(in_label, truth))
        up = result.message.get("pose", {}).get("up")
        if up is not None:
            pose_errors.append(angle_between_deg(up, -np.asarray(label.gravity)))
    out: dict[str, Any] = {
        "frames": len(pairs),
        "missing": sum(1 for r in results if not r.ok and 0 <= r.source_frame < len(labels)),
        "raw": _scores(errors["raw"], bias["raw"]),
        "smoothed": _scores(errors["smoothed"], bias["smoothed"]),
    }
    if len(errors["calibrated"]) == len(pairs):
        out["calibrated"] = _scores(errors["calibrated"], bias["calibrated"])
    if pose_errors:
        out["pose_auc_smoothed"] = pose_auc(pose_errors)
    return out


def baseline_scores(
    labels: Sequence[FrameLabel], offset: float | None = None, slope: float | None = None
) -> dict[str, Any]:
    """Scores of a constant prediction on ``labels``.

    With ``offset``/``slope`` (normalised, as in :mod:`horizon.geometry`) it is that line in every
    frame (the training-mean baseline); without them, the mount prior: the level line through each
    frame's principal point.
    """
    errors = []
    for label in labels:
        if offset is None or slope is None:
            cy = label.intrinsics.cy
            guess = Horizon(label.width, label.height, cy, cy)
        else:
            guess = Horizon.from_normalized(offset, slope, label.width, label.height)
        errors.append(max_horizon_error(guess, label.horizon))
    return _scores(errors)


def _label_free_a_tv(lines: Sequence[Horizon]) -> float:
    """Mean over frames of ``max(|d yl/dt|, |d yr/dt|) / H`` (``numpy.gradient``, per frame)."""
    if len(lines) < 2:
        return math.nan
    heights = np.array([[h.y_left / h.height, h.y_right / h.height] for h in lines])
    change = np.abs(np.gradient(heights, axis=0))
    return float(np.mean(np.max(change, axis=1)))


def estimate_a_tv(results: Sequence[FrameResult], name: str = "smoothed") -> float:
    """A_TV of the estimate itself: how fast the line moves, with no labels.

    The paper's A_TV is the mean ``|d L_e / dt|`` of the error; here the line's own border heights
    take the error's place: the mean over answered frames of ``max(|d y_left/dt|, |d y_right/dt|)``
    over the image height, by ``numpy.gradient`` along the clip (per frame). For a camera whose true
    horizon does not move it bounds the A_TV from above; on a moving camera it also contains the
    true horizon's motion (measure the truth the same way with :func:`truth_a_tv`).

    Args:
        results: the stream's results in order; frames without a horizon are skipped.
        name: ``"raw"``, ``"smoothed"`` or ``"calibrated"`` (frames without one are skipped).
    """
    if name == "calibrated":
        lines = [calibrated(r) for r in results if r.ok]
        return _label_free_a_tv([line for line in lines if line is not None])
    return _label_free_a_tv([getattr(r, name) for r in results if r.ok])


def truth_a_tv(lines: Sequence[Horizon]) -> float:
    """The same figure as :func:`estimate_a_tv` for ground-truth lines (how fast the truth moves)."""
    return _label_free_a_tv(lines)


def steadiness(results: Sequence[FrameResult]) -> dict[str, Any]:
    """How much the estimates move between consecutive answered frames (no labels needed).

    Returns:
        For ``raw``, ``smoothed`` (and ``calibrated`` when every frame has one): ``a_tv`` (:func:`estimate_a_tv`), mean absolute frame-to-frame
        change of the line's centre height (fraction of the image height) and slope (degrees), and
        the standard deviation of each over the clip; plus the smoothed roll and pitch statistics.
    """
    answered = [r for r in results if r.ok]
    out: dict[str, Any] = {"frames": len(answered)}
    if len(answered) < 2:
        return out
    with_calibrated = all(calibrated(r) is not None for r in answered)
    for name in ("raw", "smoothed", "calibrated") if with_calibrated else ("raw", "smoothed"):
        lines = [
            line
            for line in (
                calibrated(r) if name == "calibrated" else getattr(r, name) for r in answered
            )
            if line is not None
        ]
        offsets = np.array([h.offset for h in lines])
        slopes = np.degrees(np.array([h.slope for h in lines]))
        out[name] = {
            "a_tv": estimate_a_tv(answered, name),
            "mean_abs_change_offset": float(np.mean(np.abs(np.diff(offsets)))),
            "mean_abs_change_slope_deg": float(np.mean(np.abs(np.diff(slopes)))),
            "std_offset": float(np.std(offsets)),
            "std_slope_deg": float(np.std(slopes)),
        }
    rolls = np.array([r.roll_deg for r in answered])
    pitches = np.array([r.pitch_deg for r in answered])
    out["roll_deg"] = {"mean": float(np.mean(rolls)), "std": float(np.std(rolls))}
    out["pitch_deg"] = {"mean": float(np.mean(pitches)), "std": float(np.std(pitches))}
    return out


def format_scores(scores: dict[str, Any]) -> str:
    """Human-readable lines of :func:`evaluate`'s output."""
    lines = [f"{scores['frames']} frames with labels ({scores['missing']} sent without a result)"]
    for name in ("raw", "smoothed", "calibrated"):
        if name not in scores:
            continue
        s = scores[name]
        bias = ""
        if "bias_left" in s:
            bias = f"  bias L/R {s['bias_left']:+.4f}/{s['bias_right']:+.4f}"
        lines.append(
            f"  {name:10s} AUC {100 * s['auc']:.2f}%  MSE {s['mse']:.6f}  A_TV {s['a_tv']:.5f}  "
            f"mean L_e {s['mean_error']:.4f}{bias}"
        )
    if not math.isnan(scores.get("pose_auc_smoothed", math.nan)):
        lines.append(f"  pose AUC (smoothed, 5 deg): {100 * scores['pose_auc_smoothed']:.2f}%")
    return "\n".join(lines)
