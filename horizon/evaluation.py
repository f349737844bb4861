"""``horizon evaluate``: a model against the baselines of the paper's Table 1, in one run.

Every sequence is processed whole and in order, with the recurrent state carried from frame to
frame (and reset between sequences). A prediction, made in the network's input image, is mapped back
into each label's own image with the frame's :class:`~horizon.geometry.ImageFit`, and the error is the
maximum horizon error ``L_e`` of :func:`horizon.geometry.max_horizon_error` there (for the KITTI
625x190 paper format this is the paper's measure). The methods compared:

``model``            the checkpoint (``.pt``) or ONNX model given with ``--model``;
``model_smoothed``   its per-frame ``(offset, slope)`` smoothed exponentially, warm-started
                     (:func:`horizon.smoothing.exponential_smoothing`; ``--smoothing``, default
                     :data:`horizon.smoothing.DEFAULT_SMOOTHING`);
``model_calibrated`` its lines through a fresh mount estimator per sequence, as a stream of the
                     service computes them (:func:`horizon.calibration.calibrate_sequence`, with
                     the service's default intrinsics ``Intrinsics.default_for(W, H)``); on in
                     ``horizon evaluate`` (``--no-calibration``: off), and the frames until the
                     mount's sd is under 0.5 degrees per sequence;
``model_calibrated_edges`` the same with each line first turned about the optical axis until the
                     frame's near-vertical edges agree with it (:func:`horizon.edges.refine`), as a
                     stream with ``calibration.edges`` on computes it (``--no-edges``: off);
``model_calibrated_motion`` the same (edges included unless ``--no-edges``) with each line then
                     moved up or down through the frame's focus of expansion, the epipole of the
                     previous frame and this one (:func:`horizon.motion.epipole`), where it has
                     one, as a stream with ``calibration.motion`` on computes it (``--no-motion``:
                     off);
``single``           the single-frame twin (``--single``), and ``single_smoothed``;
``training_mean``    the mean training horizon (:class:`horizon.baselines.TrainingMean`);
``mount_prior``      a level horizon through the principal point;
``vp``               the ``lu-vp-detect`` vanishing-point baseline (``--vp``);
``compare:NAME``     any further model files (``--compare NAME=PATH``), e.g. an earlier default.

Every row also gives its mean signed border bias (``bias_left``, ``bias_right``: estimate minus
truth at ``x = 0`` and ``x = W``, over the image height; positive when the estimate lies below).

Outputs in ``--out``: ``metrics.json``, ``table.md``, ``per_frame.csv``, ``cumulative.png`` and
``trajectories/<sequence>.png``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from horizon.baselines import TrainingMean, VanishingPointBaseline, mount_prior
from horizon.calibration import CalibrationParams, calibrate_sequence, frames_to_settle
from horizon.data.labels import FrameLabel
from horizon.geometry import (
    Horizon,
    ImageFit,
    Intrinsics,
    angle_between_deg,
    max_horizon_error,
    up_from_horizon,
)
from horizon.imaging import InputShape
from horizon.memory import keep_freed_memory
from horizon.metrics import (
    average_total_variation,
    horizon_auc,
    mse,
    paper_horizon_auc,
    pose_auc,
)
from horizon.predictors import Predictor, load_predictor
from horizon.smoothing import DEFAULT_SMOOTHING, check_alpha, exponential_smoothing

FloatArray = npt.NDArray[np.float64]
METHOD_LABELS = {
    "model": "{name}",
    "model_smoothed": "{name} + smoothing (α={alpha:g})",
    "model_calibrated": "{name} + calibration (mount τ={tau:g} frames)",
    "model_calibrated_edges": "{name} + edges + calibration (mount τ={tau:g} frames)",
    "model_calibrated_motion": "{name} + {edges}motion + calibration (mount τ={tau:g} frames)",
    "single": "{single}",
    "single_smoothed": "{single} + smoothing (α={alpha:g})",
    "training_mean": "training mean",
    "mount_prior": "mount prior (level, through principal point)",
    "vp": "vanishing points (lu-vp-detect)",
}


class EvaluationError(RuntimeError):
    """Evaluation cannot run as asked (unknown model file type, missing training mean, ...)."""


# -- data ------------------------------------------------------------------------------------------
@dataclass
class EvalSequence:
    """One whole sequence: its labels and folder (frames are loaded per predictor)."""

    name: str
    folder: Path
    labels: list[FrameLabel]


def _iter_sequences(
    spec: str,
    width: int,
    height: int,
    fit: str,
    pad_value: int,
    input_shape: InputShape | None = None,
) -> Iterator[tuple[EvalSequence, Iterator[npt.NDArray[np.uint8]], list[ImageFit]]]:
    """Sequences of ``spec`` with lazily fitted HWC RGB frames and each frame's fit (a
    content-shaped model's ``input_shape``: each sequence at its own shape, as the service runs it)."""
    from horizon.data.datasets import iter_eval_sequences

    for item in iter_eval_sequences(spec, width, height, fit, pad_value, input_shape):
        sequence = EvalSequence(
            _sequence_key(item.name, item.folder), Path(item.folder), item.labels
        )
        frames = (np.ascontiguousarray(f.transpose(1, 2, 0)) for f in item.iter_frames())
        yield sequence, frames, list(item.fits)


def _sequence_key(name: str, folder: Path) -> str:
    # Two folders may hold sequences of the same name (e.g. a drive and its rotated copy).
    return f"{name}@{folder}"


def _label_sequences(spec: str) -> list[EvalSequence]:
    from horizon.data.datasets import iter_eval_sequences

    # Any input size will do: only labels and folders are used, and frames are never decoded.
    return [
        EvalSequence(_sequence_key(item.name, item.folder), Path(item.folder), list(item.labels))
        for item in iter_eval_sequences(spec, 64, 32, "letterbox", 127)
    ]


# -- per-method results ----------------------------------------------------------------------------
@dataclass
class MethodResult:
    """Per-frame estimates of one method, grouped by sequence (lines in each label's image)."""

    horizons: dict[str, list[Horizon]] = field(default_factory=dict)


def _cache_file(cache_dir: Path, predictor: Predictor, spec: str) -> Path | None:
    """Where this model's predictions on ``spec`` are cached: keyed by the model file's path, size
    and modification time, so a checkpoint that changes (a run still training) is never reused."""
    source = getattr(predictor, "source_path", None)
    if source is None:
        return None
    stat = Path(source).stat()
    text = f"{Path(source).resolve()}|{stat.st_size}|{stat.st_mtime_ns}|{Path(spec).resolve()}"
    rule = predictor.input_shape
    if rule is not None:  # content-shaped: frames fitted per sequence (older caches letterboxed)
        text += f"|{rule}"
    return cache_dir / f"{hashlib.sha1(text.encode()).hexdigest()[:20]}.npz"


def _predict_model(
    predictor: Predictor,
    spec: str,
    smoothing: float | None,
    cache_dir: Path | None = None,
) -> tuple[MethodResult, MethodResult, float]:
    """Raw and (with a ``smoothing`` alpha; ``None``: not computed) smoothed lines per sequence."""
    raw, smooth = MethodResult(), MethodResult()
    frames_done, seconds = 0, 0.0
    cache = None if cache_dir is None else _cache_file(cache_dir, predictor, spec)
    cached: dict[str, Any] = {}
    if cache is not None and cache.is_file():
        with np.load(cache) as archive:
            cached = {key: archive[key] for key in archive.files}
    computed: dict[str, FloatArray] = {}
    for sequence, frames, fits in _iter_sequences(
        spec,
        predictor.input_width,
        predictor.input_height,
        predictor.fit,
        predictor.pad_value,
        predictor.input_shape,
    ):
        if sequence.name in cached:
            normalized = cached[sequence.name]
        else:
            start = time.perf_counter()
            normalized = predictor.predict_sequence(frames)
            seconds += time.perf_counter() - start
            frames_done += len(normalized)
        computed[sequence.name] = normalized
        if len(normalized) != len(sequence.labels):
            raise EvaluationError(
                f"{sequence.name}: {len(normalized)} predictions for {len(sequence.labels)} labels"
            )
        variants = [(raw, normalized)]
        if smoothing is not None:
            variants.append((smooth, exponential_smoothing(normalized, smoothing)))
        for target, values in variants:
            target.horizons[sequence.name] = [
                fit.inverse(
                    Horizon.from_normalized(float(o), float(s), fit.dst_width, fit.dst_height)
                )
                for (o, s), fit in zip(values, fits, strict=True)
            ]
    if frames_done:
        ms_per_frame = 1000.0 * seconds / frames_done
    else:
        ms_per_frame = float(cached.get("__ms_per_frame__", np.nan))
    if cache is not None and frames_done:
        cache.parent.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, Any] = {"__ms_per_frame__": np.float64(ms_per_frame), **computed}
        np.savez(cache, **arrays)
    return raw, smooth, ms_per_frame


def signed_error(estimate: Horizon, truth: Horizon) -> float:
    """``L_e`` signed by the border where it is largest: positive when the estimate lies below."""
    left = estimate.y_left - truth.y_left
    right = estimate.y_right - truth.y_right
    worst = left if abs(left) >= abs(right) else right
    return worst / truth.height


def pose_error_deg(estimate: Horizon, label: FrameLabel) -> float:
    """Angle between the up vector implied by the estimated line (with the label's K) and the true
    up (minus the label's gravity)."""
    up = up_from_horizon(estimate, label.intrinsics)
    return angle_between_deg(up, -np.asarray(label.gravity, dtype=np.float64))


def method_metrics(result: MethodResult, sequences: Sequence[EvalSequence]) -> dict[str, Any]:
    """The paper's metrics of one method over all frames of all sequences."""
    errors, per_sequence, poses, left, right = [], [], [], [], []
    for sequence in sequences:
        horizons = result.horizons[sequence.name]
        for h, label in zip(horizons, sequence.labels, strict=True):
            left.append((h.y_left - label.y_left) / label.height)
            right.append((h.y_right - label.y_right) / label.height)
        sequence_errors = [
            max_horizon_error(h, label.horizon)
            for h, label in zip(horizons, sequence.labels, strict=True)
        ]
        per_sequence.append(sequence_errors)
        errors.extend(sequence_errors)
        for h, label in zip(horizons, sequence.labels, strict=True):
            try:
                poses.append(pose_error_deg(h, label))
            except ValueError:
                poses.append(180.0)
    return {
        "auc_horizon": horizon_auc(errors),
        "auc_horizon_paper": paper_horizon_auc(errors),
        "mse": mse(errors),
        "atv": average_total_variation(per_sequence),
        "auc_pose": pose_auc(poses),
        "mean_error": float(np.mean(errors)),
        "median_error": float(np.median(errors)),
        "bias_left": float(np.mean(left)),
        "bias_right": float(np.mean(right)),
        "n_frames": len(errors),
        "n_sequences": len(per_sequence),
    }


def calibrated_result(
    raw: MethodResult, sequences: Sequence[EvalSequence], params: CalibrationParams
) -> tuple[MethodResult, dict[str, int | None]]:
    """The raw lines through a fresh mount estimator per sequence (the service's default
    intrinsics for each label's image), and the frames each needs until its mount sd is under
    ``params.calibrated_sd_deg`` (None: never)."""
    result, settle = MethodResult(), {}
    for sequence in sequences:
        lines = raw.horizons[sequence.name]
        intrinsics = [Intrinsics.default_for(h.width, h.height) for h in lines]
        result.horizons[sequence.name], poses = calibrate_sequence(lines, intrinsics, params)
        settle[sequence.name] = frames_to_settle(poses, params.calibrated_sd_deg)
    return result, settle


def edge_turned(raw: MethodResult, sequences: Sequence[EvalSequence]) -> MethodResult:
    """The raw lines each turned by its frame's near-vertical edges (:func:`horizon.edges.refine`,
    the service's default intrinsics), as the service's ``calibration.edges`` measures them."""
    import cv2

    from horizon.edges import find_segments, refine

    result = MethodResult()
    for sequence in sequences:
        turned = []
        for line, label in zip(raw.horizons[sequence.name], sequence.labels, strict=True):
            path = sequence.folder / label.image
            # decoded in colour and made grey as the service's decode pool does
            bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if bgr is None:
                raise EvaluationError(f"{path}: cannot read the image")
            image: npt.NDArray[np.uint8] = np.asarray(bgr, dtype=np.uint8)
            k = Intrinsics.default_for(line.width, line.height)
            turned.append(refine(line, k, find_segments(image, bgr=True)).horizon)
        result.horizons[sequence.name] = turned
    return result


def motion_moved(
    lines: MethodResult, sequences: Sequence[EvalSequence]
) -> tuple[MethodResult, dict[str, int]]:
    """Each line moved through its frame's focus of expansion (the epipole of the previous frame
    and this one, :func:`horizon.motion.epipole`, on frames reduced to
    :data:`horizon.motion.WIDTH`), unchanged where there is none, as the service's
    ``calibration.motion`` measures them; and per sequence how many frames had one."""
    import cv2

    from horizon.motion import epipole, reduce, through

    result, found = MethodResult(), {}
    for sequence in sequences:
        moved, earlier, count = [], None, 0
        for line, label in zip(lines.horizons[sequence.name], sequence.labels, strict=True):
            path = sequence.folder / label.image
            # decoded in colour and made grey as the service's decode pool does
            bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if bgr is None:
                raise EvaluationError(f"{path}: cannot read the image")
            grey = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
            later = reduce(grey)
            point = None
            if earlier is not None and earlier.shape == later.shape:
                point = epipole(earlier, later)
            if point is not None:
                # into the line's pixels (the label's image), as the service maps it into the sent
                sent = point.scaled(line.width / later.shape[1], line.height / later.shape[0])
                moved.append(through(line, sent.x, sent.y))
                count += 1
            else:
                moved.append(line)
            earlier = later
        result.horizons[sequence.name] = moved
        found[sequence.name] = count
    return result, found


# -- the run ----------------------------------------------------------------------------------------
def _baseline(
    sequences: Sequence[EvalSequence], predict: Callable[[FrameLabel, EvalSequence], Horizon]
) -> MethodResult:
    result = MethodResult()
    for sequence in sequences:
        result.horizons[sequence.name] = [predict(label, sequence) for label in sequence.labels]
    return result


def _training_mean(args: argparse.Namespace, extra: dict[str, Any]) -> TrainingMean | None:
    if args.train_mean_from:
        from horizon.data.datasets import parse_spec

        return TrainingMean.from_folders([parse_spec(s).path for s in args.train_mean_from])
    if "train_mean" in extra:
        return TrainingMean.from_dict(extra["train_mean"])
    return None


def evaluate_methods(
    data: str,
    model: Predictor,
    out: str | Path,
    *,
    single: Predictor | None = None,
    train_mean: TrainingMean | None = None,
    vp: bool = False,
    name: str | None = None,
    single_name: str | None = None,
    title: str | None = None,
    max_plots: int = 6,
    seed: int = 0,
    sources: dict[str, str | None] | None = None,
    cache_dir: str | Path | None = None,
    compare: dict[str, Predictor] | None = None,
    smoothing: float = DEFAULT_SMOOTHING,
    calibration: CalibrationParams | None = None,
    edges: bool = False,
    motion: bool = False,
) -> dict[str, Any]:
    """Run the model and every baseline on ``data`` and write the outputs into ``out``.

    Args:
        data: dataset folder (label format).
        model: the model to evaluate; ``single``: its single-frame twin (optional).
        train_mean: the training-mean baseline (skipped when ``None``).
        vp: also run the vanishing-point baseline (about 50-100 ms per frame).
        name, single_name, title: display names in the table.
        max_plots: trajectory plots to draw (sequences spread over the set).
        seed: the VP baseline's RANSAC seed.
        sources: file names recorded in ``metrics.json`` (``model``, ``single``).
        cache_dir: keep each model file's predictions here and reuse them while the file is
            unchanged (so the twin can be evaluated while the main model still trains).
        compare: further models by display name, each a row ``compare:NAME`` (unsmoothed).
        smoothing: alpha of the smoothed rows (:func:`horizon.smoothing.exponential_smoothing`).
        calibration: the mount estimator of the ``model_calibrated`` row (None: no such row).
        edges: with ``calibration``, also the ``model_calibrated_edges`` row.
        motion: with ``calibration``, also the ``model_calibrated_motion`` row (on top of the
            edges when ``edges``).

    Returns:
        The ``metrics.json`` document.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sequences = _label_sequences(data)
    results: dict[str, MethodResult] = {}
    timing: dict[str, float] = {}
    cache = None if cache_dir is None else Path(cache_dir)
    results["model"], results["model_smoothed"], timing["model"] = _predict_model(
        model, data, smoothing, cache_dir=cache
    )
    if single is not None:
        results["single"], results["single_smoothed"], timing["single"] = _predict_model(
            single, data, smoothing, cache_dir=cache
        )
    settle: dict[str, int | None] = {}
    settle_edges: dict[str, int | None] = {}
    settle_motion: dict[str, int | None] = {}
    epipoles: dict[str, int] = {}
    if calibration is not None:
        results["model_calibrated"], settle = calibrated_result(
            results["model"], sequences, calibration
        )
        turned = edge_turned(results["model"], sequences) if edges else results["model"]
        if edges:
            results["model_calibrated_edges"], settle_edges = calibrated_result(
                turned, sequences, calibration
            )
        if motion:
            moved, epipoles = motion_moved(turned, sequences)
            results["model_calibrated_motion"], settle_motion = calibrated_result(
                moved, sequences, calibration
            )
    for other_name, other in (compare or {}).items():
        results[f"compare:{other_name}"], _, timing[other_name] = _predict_model(
            other, data, None, cache_dir=cache
        )
    if train_mean is not None:
        mean = train_mean
        results["training_mean"] = _baseline(
            sequences, lambda label, _s: mean.predict(label.width, label.height)
        )
    results["mount_prior"] = _baseline(sequences, lambda label, _s: mount_prior(label))
    vp_failures = None
    if vp:
        detector = VanishingPointBaseline(seed=seed)
        start = time.perf_counter()
        results["vp"] = _baseline(sequences, lambda label, s: detector.predict(label, s.folder))
        timing["vp"] = 1000.0 * (time.perf_counter() - start) / max(detector.frames, 1)
        vp_failures = detector.failures

    labels = {
        key: key.partition(":")[2]
        if key.startswith("compare:")
        else METHOD_LABELS[key].format(
            name=name or model.name,
            single=single_name or (single.name if single is not None else "single"),
            alpha=smoothing,
            tau=calibration.time_constant_frames if calibration else 0,
            edges="edges + " if edges else "",
        )
        for key in results
    }
    metrics = {key: method_metrics(result, sequences) for key, result in results.items()}
    document: dict[str, Any] = {
        "data": str(data),
        **(sources or {}),
        "training_mean": None if train_mean is None else train_mean.to_dict(),
        "smoothing_alpha": smoothing,
        "smoothing": "exponential, warm-started (horizon.smoothing.exponential_smoothing)",
        "calibration": None
        if calibration is None
        else {
            "params": asdict(calibration),
            "settle_frames": settle,
            **({"settle_frames_edges": settle_edges} if edges else {}),
            **(
                {"settle_frames_motion": settle_motion, "epipole_frames": epipoles}
                if motion
                else {}
            ),
        },
        "vp_failures": vp_failures,
        "ms_per_frame": timing,
        "labels": labels,
        "methods": metrics,
    }
    sizes = sorted({(s.labels[0].width, s.labels[0].height) for s in sequences})
    if len(sizes) > 1:
        # Mixed frame shapes (e.g. KITTI-shaped and 16:9 synthetic sequences): each on its own too.
        document["by_size"] = {
            f"{w}x{h}": {
                key: method_metrics(
                    result,
                    [s for s in sequences if (s.labels[0].width, s.labels[0].height) == (w, h)],
                )
                for key, result in results.items()
            }
            for w, h in sizes
        }
    (out / "metrics.json").write_text(json.dumps(document, indent=2) + "\n")
    (out / "table.md").write_text(markdown_table(document, title=title or str(data)))
    _write_per_frame(out / "per_frame.csv", results, sequences)
    _write_plots(out, results, labels, sequences, max_plots)
    return document


def evaluate(args: argparse.Namespace) -> dict[str, Any]:
    """``horizon evaluate`` with parsed arguments: load the model files, then
    :func:`evaluate_methods`."""
    check_alpha(args.smoothing)  # a bad --smoothing fails before any model loads
    model = load_predictor(args.model)
    single = load_predictor(args.single) if args.single else None
    compare: dict[str, Predictor] = {}
    for item in args.compare:
        other_name, sep, path = item.partition("=")
        if not sep or not other_name or not path:
            raise EvaluationError(f"--compare takes NAME=PATH, got {item!r}")
        compare[other_name] = load_predictor(path)
    return evaluate_methods(
        args.data,
        model,
        args.out,
        single=single,
        train_mean=_training_mean(args, getattr(model, "extra", {}) or {}),
        vp=args.vp,
        name=args.name,
        single_name=args.single_name,
        title=args.title,
        max_plots=args.max_plots,
        seed=args.seed,
        sources={"model": str(args.model), "single": str(args.single) if args.single else None},
        cache_dir=args.prediction_cache,
        compare=compare,
        smoothing=args.smoothing,
        calibration=None
        if args.no_calibration
        else CalibrationParams(time_constant_frames=args.calibration_time_constant),
        edges=not args.no_edges,
        motion=not args.no_motion,
    )


def markdown_table(document: dict[str, Any], title: str = "") -> str:
    """The paper's Table 1 layout: AUC and MSE, A_TV (x 10^-3), plus the pose AUC."""
    lines = []
    if title:
        lines += [f"### {title}", ""]
    lines += _rows(document["methods"], document["labels"])
    for size, methods in document.get("by_size", {}).items():
        lines += ["", f"Frames of {size} only:", ""]
        lines += _rows(methods, document["labels"])
    notes = []
    calibration = document.get("calibration")
    if calibration and calibration.get("settle_frames"):
        frames = list(calibration["settle_frames"].values())
        settled = sorted(f for f in frames if f is not None)
        text = (
            f"falls under {calibration['params']['calibrated_sd_deg']:g}° after "
            f"{settled[0]}-{settled[-1]} frames (median {settled[len(settled) // 2]})"
            if settled
            else f"stays above {calibration['params']['calibrated_sd_deg']:g}° in every sequence"
        )
        unsettled = len(frames) - len(settled)
        notes.append(
            f"Calibration: the mount's sd {text}"
            + (
                f"; not within {unsettled} of {len(frames)} sequences"
                if unsettled and settled
                else ""
            )
            + "."
        )
    if document.get("vp_failures"):
        notes.append(
            f"VP baseline: no triplet found in {document['vp_failures']} frame(s); "
            "those frames use the mount prior."
        )
    if document.get("ms_per_frame"):
        timing = ", ".join(f"{k} {v:.1f} ms/frame" for k, v in document["ms_per_frame"].items())
        notes.append(
            f"Time (decode + fit + inference, on the machine and load of that run): {timing}."
        )
    if notes:
        lines += ["", *notes]
    return "\n".join(lines) + "\n"


def _rows(methods: dict[str, dict[str, Any]], labels: dict[str, str]) -> list[str]:
    lines = [
        "| method | AUC (%) | AUC, paper code (%) | MSE (×10⁻³) | A_TV (×10⁻³) | pose AUC (%) "
        "| frames | sequences | bias left / right (×10⁻³) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, m in methods.items():
        lines.append(
            f"| {labels[key]} | {100 * m['auc_horizon']:.2f} | "
            f"{100 * m['auc_horizon_paper']:.2f} | {1000 * m['mse']:.3f} | {1000 * m['atv']:.3f} | "
            f"{100 * m['auc_pose']:.2f} | {m['n_frames']} | {m['n_sequences']} | "
            f"{1000 * m.get('bias_left', math.nan):+.1f} / {1000 * m.get('bias_right', math.nan):+.1f} |"
        )
    return lines


def _write_per_frame(
    path: Path, results: dict[str, MethodResult], sequences: Sequence[EvalSequence]
) -> None:
    keys = list(results)
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(
            ["sequence", "frame", "true_y_left", "true_y_right"]
            + [f"{k}_{what}" for k in keys for what in ("y_left", "y_right", "error")]
        )
        for sequence in sequences:
            for index, label in enumerate(sequence.labels):
                row: list[Any] = [sequence.name, label.frame, label.y_left, label.y_right]
                for key in keys:
                    h = results[key].horizons[sequence.name][index]
                    row += [
                        f"{h.y_left:.3f}",
                        f"{h.y_right:.3f}",
                        f"{max_horizon_error(h, label.horizon):.6f}",
                    ]
                writer.writerow(row)


def _write_plots(
    out: Path,
    results: dict[str, MethodResult],
    labels: dict[str, str],
    sequences: Sequence[EvalSequence],
    max_plots: int,
) -> None:
    from horizon.plots import plot_cumulative_histogram, plot_trajectory

    errors = {
        labels[key]: [
            max_horizon_error(h, label.horizon)
            for sequence in sequences
            for h, label in zip(result.horizons[sequence.name], sequence.labels, strict=True)
        ]
        for key, result in results.items()
    }
    plot_cumulative_histogram(errors, out / "cumulative.png")
    shown = [
        k
        for k in (
            "model",
            "model_smoothed",
            "model_calibrated",
            "model_calibrated_edges",
            "single",
            "mount_prior",
            "vp",
        )
        if k in results
    ]
    for index, sequence in enumerate(_spread(sequences, max_plots)):
        truth = [label.horizon for label in sequence.labels]
        estimates = {}
        for key in shown:
            hs = results[key].horizons[sequence.name]
            estimates[labels[key]] = (
                np.array([h.offset for h in hs]),
                np.array([h.slope for h in hs]),
                np.array([signed_error(h, t) for h, t in zip(hs, truth, strict=True)]),
            )
        name = sequence.labels[0].sequence
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
        plot_trajectory(
            [t.offset for t in truth],
            [t.slope for t in truth],
            estimates,
            out / "trajectories" / f"{index:02d}_{safe}.png",
            title=f"{name} ({sequence.folder.name})",
        )


def _spread(sequences: Sequence[EvalSequence], count: int) -> list[EvalSequence]:
    """Up to ``count`` sequences spread evenly over the list (all of them when there are fewer)."""
    if count <= 0:
        return []
    if len(sequences) <= count:
        return list(sequences)
    picks = np.linspace(0, len(sequences) - 1, count).round().astype(int)
    return [sequences[int(i)] for i in sorted(set(picks.tolist()))]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="horizon evaluate",
        description="Evaluate a model (.pt checkpoint or .onnx) against the baselines of the "
        "paper's Table 1 on whole sequences.",
    )
    parser.add_argument("--model", required=True, help="checkpoint (.pt) or exported model (.onnx)")
    parser.add_argument("--data", required=True, help="dataset spec: PATH or rotate:PATH")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--single", help="the single-frame twin (.pt or .onnx) to compare")
    parser.add_argument(
        "--train-mean-from",
        nargs="+",
        metavar="SPEC",
        help="training data for the training-mean baseline (default: the mean stored in the "
        "checkpoint by 'horizon train')",
    )
    parser.add_argument("--vp", action="store_true", help="also run the vanishing-point baseline")
    parser.add_argument("--name", help="the model's name in the table (default: its preset)")
    parser.add_argument("--single-name", help="the twin's name in the table")
    parser.add_argument("--title", help="the table's heading (default: the data spec)")
    parser.add_argument("--max-plots", type=int, default=6, help="trajectory plots to draw")
    parser.add_argument("--seed", type=int, default=0, help="seed of the VP baseline's RANSAC")
    parser.add_argument(
        "--prediction-cache",
        help="folder keeping each model file's predictions for reuse while the file is unchanged",
    )
    parser.add_argument(
        "--compare",
        nargs="*",
        default=[],
        metavar="NAME=PATH",
        help="further model files (.pt or .onnx), one table row each (e.g. an earlier default)",
    )
    parser.add_argument(
        "--smoothing",
        type=float,
        default=DEFAULT_SMOOTHING,
        help="alpha of the smoothed rows: the newest frame's weight once the average is 1/alpha "
        "frames long (warm-started exponential smoothing; 1 = off)",
    )
    parser.add_argument(
        "--no-calibration",
        action="store_true",
        help="leave out the calibrated row (the service's per-stream mount estimate)",
    )
    parser.add_argument(
        "--no-edges",
        action="store_true",
        help="leave out the calibrated row with edges (lines turned by the frame's near-vertical "
        "edges before the mount estimate, horizon.edges)",
    )
    parser.add_argument(
        "--no-motion",
        action="store_true",
        help="leave out the calibrated row with motion (lines moved through the frame's focus of "
        "expansion before the mount estimate, horizon.motion)",
    )
    parser.add_argument(
        "--calibration-time-constant",
        type=float,
        default=CalibrationParams().time_constant_frames,
        help="the mount estimate's memory in frames (horizon.calibration)",
    )
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    keep_freed_memory()  # torch checkpoints: no page-fault storm per chunk (horizon.memory)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    try:
        document = evaluate(args)
    except (EvaluationError, ValueError, OSError) as exc:
        print(f"horizon evaluate: {exc}", file=sys.stderr)
        return 1
    print(Path(args.out, "table.md").read_text(), end="")
    model = document["methods"]["model"]
    if not math.isfinite(model["auc_horizon"]):
        return 1
    return 0
