"""``horizon export``: a checkpoint -> one-step ONNX (+ parity check, int8 copy, Triton repository).

Examples::

    horizon export --checkpoint runs/tchl_effnet/best.pt --out models/default.onnx --verify \\
        --metrics-json runs/eval_kitti/metrics.json \\
        --int8 --calibration data_cache/kitti:300,synth:200 --eval-frames data_cache/kitti \\
        --triton-repo models/triton

Everything measured (parity, int8 comparison and speed) is printed and written to a JSON report
next to the output (``NAME.export.json``).

``--content-shaped`` writes one graph with a dynamic height and width (multiples of the trunk's
stride) and records the shape rule (:class:`horizon.imaging.InputShape`) in its metadata::

    horizon export --checkpoint runs/x/best.pt --out runs/x/content.onnx --content-shaped \
        --shape-target 448 --verify

``--verify`` then checks parity at the reference shape and at every shape of ``--verify-shapes``
(default: the shapes the rule gives KITTI, 16:9 and 4:3 frames).

A quantisation-aware checkpoint (``horizon train --qat``) exports as a QDQ int8 graph whose whole
trunk onnxruntime runs as ``QLinearConv`` (:mod:`model_export.qat`); ``--verify`` checks it against
the torch fake-quant model and counts the int8 kernels, ``--qat-compare FP32.onnx`` measures its
lines (AUC on ``--eval-frames``, at the reference shape) and speed against an fp32 file; with
``--content-shaped`` it is content-shaped as an fp32 export is, parity checked at each shape::

    horizon export --checkpoint runs/qat/default_qat/ema.pt --out runs/qat/default_qat.onnx \
        --verify --qat-compare models/default.onnx --eval-frames data_cache/kitti/paper:400
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import onnx

from horizon.imaging import SHAPE_MODES, InputShape, InputShapeError
from model_export.frames import FrameSet, FrameSpecError, default_frames, parse_frame_spec
from model_export.onnx_export import (
    DEFAULT_OPSET,
    EXPORTER,
    ExportError,
    build_metadata,
    export_step_onnx,
    get_metadata,
    metadata_json,
    read_raw_metadata,
    set_metadata,
)
from model_export.parity import FP32_TOLERANCE, MIN_STEPS, check_parity, check_parity_shapes

# Frame sizes whose chosen shapes --verify checks by default: KITTI, 16:9 dashcams, 4:3 cameras.
COMMON_FRAME_SIZES: dict[str, tuple[int, int]] = {
    "kitti 1242x375": (1242, 375),
    "16:9 1920x1080": (1920, 1080),
    "4:3 640x480": (640, 480),
}

DEFAULT_CALIBRATION = "synth:300"
INT8_MAX_AUC_CHANGE = 0.5  # percentage points, either way
INT8_MAX_MEAN_LE = 0.005  # mean L_e between the int8 and fp32 lines
_TRAINING_KEYS = ("epoch", "global_step", "best_auc", "elapsed_s", "schedule", "train_mean", "args")


def training_summary(extra: dict[str, Any], config: dict[str, Any]) -> dict[str, Any]:
    """What the model file records about its training: the checkpoint's JSON-able summary keys.

    The optimiser and RNG state are left out; of the history only the last epoch's row is kept.
    ``train_mean`` is kept whole: ``horizon evaluate`` uses it for the training-mean baseline.
    """
    summary: dict[str, Any] = {"config": config}
    for key in _TRAINING_KEYS:
        if key in extra:
            summary[key] = extra[key]
    history = extra.get("history")
    if isinstance(history, list) and history:
        summary["last_epoch"] = history[-1]
    cleaned: dict[str, Any] = json.loads(json.dumps(summary, default=str))
    return cleaned


def metrics_summary(paths: list[Path]) -> dict[str, Any]:
    """Model-card metrics from ``horizon evaluate`` ``metrics.json`` files (or any JSON object).

    Raises:
        ExportError: when a file is missing or not a JSON object.
    """
    evaluations = []
    for path in paths:
        try:
            document = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ExportError(f"--metrics-json {path}: {exc}") from exc
        if not isinstance(document, dict):
            raise ExportError(f"--metrics-json {path}: not a JSON object")
        if isinstance(document.get("methods"), dict):
            methods = document["methods"]
            kept = {k: methods[k] for k in ("model", "model_smoothed", "single") if k in methods}
            evaluations.append({"data": document.get("data"), "source": str(path), **kept})
        else:
            evaluations.append({"source": str(path), **document})
    return {"evaluations": evaluations} if evaluations else {}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="horizon export",
        description="Export one recurrent step of a checkpoint to ONNX (state as explicit I/O).",
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", type=Path, help="a horizon checkpoint (.pt)")
    source.add_argument(
        "--preset", help="export an untrained preset instead (tests, benchmarks; never ship it)"
    )
    parser.add_argument("--out", type=Path, required=True, help="the .onnx file to write")
    parser.add_argument("--opset", type=int, default=DEFAULT_OPSET, help="ONNX opset (>= 18)")
    parser.add_argument("--verify", action="store_true", help="check parity with the torch model")
    parser.add_argument(
        "--verify-frames",
        help=f"frame spec for --verify (default: a >= {MIN_STEPS}-frame sequence from data_cache/, "
        "else synthetic)",
    )
    parser.add_argument("--verify-steps", type=int, default=MIN_STEPS, help="parity steps")
    parser.add_argument("--int8", action="store_true", help="also write a static-QDQ int8 copy")
    parser.add_argument(
        "--calibration",
        default=DEFAULT_CALIBRATION,
        help="frame spec to calibrate int8 on, e.g. 'data_cache/kitti:300,synth:200'",
    )
    parser.add_argument("--int8-out", type=Path, help="int8 file (default NAME_int8.onnx)")
    parser.add_argument(
        "--int8-scope",
        choices=("backbone", "all", "auto"),
        default="auto",
        help="quantise the backbone only (recurrent part fp32), everything, or try both and keep "
        "the faster one that qualifies (auto)",
    )
    parser.add_argument(
        "--int8-calibration",
        choices=("minmax", "percentile", "auto"),
        default="auto",
        help="activation ranges from the extremes, the 0.001-99.999th percentiles, or try both (auto)",
    )
    parser.add_argument(
        "--int8-fp32-first",
        type=int,
        nargs="+",
        default=[0],
        metavar="N",
        help="also keep the first N convolutions fp32 (the stem and early blocks); several values "
        "are each tried, like the scopes (default: 0)",
    )
    parser.add_argument(
        "--eval-frames",
        help="labelled frame spec to measure int8's AUC change on (default: the calibration spec)",
    )
    parser.add_argument(
        "--keep-int8", action="store_true", help="keep the int8 file even if it loses AUC"
    )
    shape = parser.add_argument_group("content-shaped input")
    shape.add_argument(
        "--content-shaped",
        action="store_true",
        help="dynamic height and width (stride multiples): each stream runs at its frames' own "
        "aspect, chosen by the rule below and recorded in the metadata as input_shape",
    )
    shape.add_argument(
        "--shape-mode",
        choices=SHAPE_MODES,
        help="scale frames to a target width or a target area (default: the rule the checkpoint "
        "trained at, horizon train --content-shape, else width)",
    )
    shape.add_argument(
        "--shape-target",
        type=int,
        help="target width in px (mode width) or area in px^2 (mode area); default the trained "
        "rule's, else the model's input width, or its width x height",
    )
    shape.add_argument("--shape-stride", type=int, default=32, help="the trunk's stride (32)")
    shape.add_argument("--shape-min", type=int, default=64, help="smallest side (64)")
    shape.add_argument("--shape-max", type=int, default=896, help="largest side (896)")
    shape.add_argument(
        "--verify-shapes",
        help="WxH,WxH,... shapes to check parity at (default: the rule's shapes for "
        + ", ".join(COMMON_FRAME_SIZES)
        + ")",
    )
    parser.add_argument(
        "--qat-compare",
        type=Path,
        metavar="FP32_ONNX",
        help="QAT checkpoints: compare the int8 file with this fp32 export on --eval-frames "
        "(AUC, L_e between the lines) and time both at batch 1 and 8",
    )
    parser.add_argument("--triton-repo", type=Path, help="also write a Triton model repository")
    parser.add_argument(
        "--metrics-json",
        type=Path,
        action="append",
        default=[],
        help="a 'horizon evaluate' metrics.json for the model card (repeatable)",
    )
    parser.add_argument("--report", type=Path, help="JSON report (default NAME.export.json)")
    parser.add_argument("--threads", type=int, default=0, help="onnxruntime threads (0: default)")
    return parser


def _load_model(args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    from horizon.models import create_model, load_checkpoint

    if args.checkpoint is not None:
        model, extra = load_checkpoint(args.checkpoint)
        config = model.config.to_dict()
        training = training_summary(extra, config)
        training["checkpoint"] = str(args.checkpoint)
        return model, training
    model = create_model(args.preset).eval()
    return model, {"config": model.config.to_dict(), "weights": "untrained (preset init only)"}


def _describe(comparison: Any) -> str:
    change = comparison.auc_change
    auc = (
        f"AUC {comparison.auc_fp32:.2f}% -> {comparison.auc_int8:.2f}% ({change:+.2f} points)"
        if change is not None
        else "AUC n/a (no labels)"
    )
    return (
        f"on {comparison.frames} frames: mean L_e vs fp32 {comparison.mean_le:.4f}, "
        f"max {comparison.max_le:.4f}; {auc}"
    )


def failure_reason(comparisons: dict[str, Any]) -> str:
    """Why no int8 candidate qualified, naming the one that came closest in AUC (not the fastest,
    which ``--keep-int8`` keeps); ``comparisons`` maps each candidate to its
    :class:`~model_export.quantize.PrecisionComparison`."""
    measured = {s: c for s, c in comparisons.items() if c.auc_change is not None}
    if not measured:
        return "no labelled frames to measure AUC on"
    scope = min(measured, key=lambda s: abs(float(measured[s].auc_change)))
    closest = measured[scope]
    return (
        f"closest of {len(comparisons)}: {scope}, AUC {closest.auc_change:+.2f} points, mean L_e "
        f"vs fp32 {closest.mean_le:.4f}; limits {INT8_MAX_AUC_CHANGE} and {INT8_MAX_MEAN_LE}"
    )


def _int8(args: argparse.Namespace, model: Any, report: dict[str, Any]) -> bool:
    """Quantise (each scope for ``auto``), compare with fp32, time, keep the best that qualifies."""
    from model_export.quantize import compare_precision, quantize_int8
    from model_export.speed import OnnxStepper, interleaved_ms_per_frame

    config = model.config
    size = (int(config.input_width), int(config.input_height), str(config.fit))
    calibration = parse_frame_spec(args.calibration, *size)
    evaluation = parse_frame_spec(args.eval_frames or args.calibration, *size, seed=1000)
    int8_path: Path = args.int8_out or args.out.with_name(f"{args.out.stem}_int8.onnx")
    scopes = ["backbone", "all"] if args.int8_scope == "auto" else [args.int8_scope]
    methods = (
        ["minmax", "percentile"] if args.int8_calibration == "auto" else [args.int8_calibration]
    )
    tries = [
        (scope, method, first)
        for scope in scopes
        for method in methods
        for first in dict.fromkeys(args.int8_fp32_first)
    ]
    threads = args.threads or None
    candidates: dict[str, dict[str, Any]] = {}
    for scope, method, first in tries:
        name = f"{scope}+{method}" + (f"+fp32first{first}" if first else "")
        path = int8_path.with_name(f"{int8_path.stem}.{name}.onnx") if len(tries) > 1 else int8_path
        info = quantize_int8(
            args.out,
            path,
            calibration,
            scope=scope,
            calibration_method=method,
            keep_first_convs=first,
        )
        comparison = compare_precision(args.out, path, evaluation)
        print(
            f"int8 ({name}): {info.excluded_nodes} nodes kept fp32, calibrated on "
            f"{info.calibration_frames} frames; {_describe(comparison)}"
        )
        candidates[name] = {"path": path, "info": info, "comparison": comparison, "speed": {}}
    for batch in (1, 8):
        steppers = [OnnxStepper(args.out, batch, threads)]
        steppers += [OnnxStepper(c["path"], batch, threads) for c in candidates.values()]
        fp32_ms, *int8_ms = interleaved_ms_per_frame(steppers)
        for (scope, candidate), ms in zip(candidates.items(), int8_ms, strict=True):
            candidate["speed"][f"batch{batch}"] = {
                "fp32_ms": fp32_ms,
                "int8_ms": ms,
                "speedup": fp32_ms / ms,
            }
            print(
                f"  batch {batch}: fp32 {fp32_ms:.1f} ms/frame, int8 ({scope}) {ms:.1f} (x{fp32_ms / ms:.2f})"
            )
    qualifying = [
        s
        for s, c in candidates.items()
        if c["comparison"].qualifies(INT8_MAX_AUC_CHANGE, INT8_MAX_MEAN_LE)
    ]
    chosen = min(
        qualifying or list(candidates),
        key=lambda s: float(candidates[s]["speed"]["batch1"]["int8_ms"]),
    )
    qualifies = chosen in qualifying
    report["int8"] = {
        "path": str(int8_path),
        "chosen": chosen,
        "qualifies": qualifies,
        "candidates": {
            s: {
                "quantization": c["info"].to_dict(),
                "comparison": c["comparison"].to_dict(),
                "speed": c["speed"],
            }
            for s, c in candidates.items()
        },
    }
    for scope, candidate in candidates.items():
        if scope != chosen:
            candidate["path"].unlink()
    best = candidates[chosen]
    if best["path"] != int8_path:
        best["path"].replace(int8_path)
    # The int8 file's card carries its own comparison and speed.
    proto = onnx.load(str(int8_path))
    meta = get_metadata(proto)
    metrics = dict(meta.metrics)
    metrics["int8_vs_fp32"] = {"comparison": best["comparison"].to_dict(), "speed": best["speed"]}
    set_metadata(proto, dataclasses.replace(meta, metrics=metrics))
    onnx.save_model(proto, str(int8_path))
    if qualifies:
        print(
            f"int8 qualifies (AUC within {INT8_MAX_AUC_CHANGE} points, mean L_e vs fp32 <= "
            f"{INT8_MAX_MEAN_LE}): {int8_path} "
            f"({int8_path.stat().st_size / 1e6:.1f} MB), {chosen}"
        )
        return True
    reason = failure_reason({s: c["comparison"] for s, c in candidates.items()})
    if args.keep_int8:
        print(
            f"int8 does NOT qualify ({reason}); kept {int8_path} ({chosen}) because of --keep-int8"
        )
    else:
        int8_path.unlink()
        print(f"int8 does NOT qualify ({reason}); removed {int8_path} (--keep-int8 keeps it)")
    return False


def input_shape_of(
    args: argparse.Namespace, model: Any, trained_option: list[str] | None = None
) -> InputShape | None:
    """The shape rule the arguments ask for (``None`` without ``--content-shaped``);
    ``trained_option``: the ``[MODE, TARGET]`` the checkpoint was trained at (``horizon train
    --content-shape``), the default rule, and one a fixed-shape export may not drop.

    Raises:
        ExportError: for an invalid rule, or a content-trained checkpoint without
            ``--content-shaped``.
    """
    try:
        trained = InputShape.from_option(trained_option)
    except InputShapeError as exc:
        raise ExportError(f"the checkpoint's recorded content shape: {exc}") from exc
    if not args.content_shaped:
        if trained:
            raise ExportError(
                f"this checkpoint trained content-shaped (--content-shape {trained.mode} "
                f"{trained.target}): a fixed-shape export would show it frames at another scale; "
                "add --content-shaped (its rule is the default)"
            )
        return None
    config = model.config
    width, height = int(config.input_width), int(config.input_height)
    mode = args.shape_mode or (trained.mode if trained else "width")
    target = args.shape_target
    if not target and trained and trained.mode == mode:
        target = trained.target
    target = target or (width if mode == "width" else width * height)
    if trained and (mode, target) != (trained.mode, trained.target):
        print(
            f"note: exporting with rule {mode} {target}; the checkpoint trained at "
            f"{trained.mode} {trained.target}",
            file=sys.stderr,
        )
    try:
        return InputShape(mode, target, args.shape_stride, args.shape_min, args.shape_max)
    except InputShapeError as exc:
        raise ExportError(str(exc)) from exc


def parse_shapes(text: str) -> list[tuple[int, int]]:
    """``"448x128,320x96"`` -> ``[(448, 128), (320, 96)]``.

    Raises:
        ExportError: for a malformed entry.
    """
    shapes = []
    for part in (p.strip() for p in text.split(",")):
        width, sep, height = part.partition("x")
        if not sep or not width.isdigit() or not height.isdigit():
            raise ExportError(f"--verify-shapes entry {part!r}: expected WxH, e.g. 448x128")
        shapes.append((int(width), int(height)))
    return shapes


def verify_shapes(args: argparse.Namespace, input_shape: InputShape) -> list[tuple[int, int]]:
    """The content shapes to check parity at, in order, without repeats.

    Raises:
        ExportError: when a requested shape is one the rule never accepts.
    """
    if args.verify_shapes:
        shapes = parse_shapes(args.verify_shapes)
    else:
        shapes = [input_shape.choose(w, h) for w, h in COMMON_FRAME_SIZES.values()]
    for width, height in shapes:
        if not input_shape.accepts(width, height):
            raise ExportError(
                f"--verify-shapes {width}x{height}: not a multiple of {input_shape.stride} "
                f"within {input_shape.min_side}..{input_shape.max_side}"
            )
    return list(dict.fromkeys(shapes))


def _shaped(input_shape: InputShape | None) -> str:
    """How the export line describes a content shape rule (nothing for a fixed shape)."""
    if input_shape is None:
        return ""
    return (
        f"; content-shaped ({input_shape.mode} {input_shape.target}, stride {input_shape.stride}, "
        f"sides {input_shape.min_side}..{input_shape.max_side})"
    )


def _verify_content(
    args: argparse.Namespace,
    model: Any,
    path: Path,
    shapes: list[tuple[int, int]],
    check: Callable[..., Any] | None = None,
) -> tuple[bool, dict[str, Any]]:
    """Parity of a content-shaped file at each of ``shapes`` (frames stretched to each); ``check``
    as :func:`model_export.parity.check_parity_shapes` takes it (a QAT file's is
    :func:`model_export.qat.check_qat_parity`)."""
    frames = {}
    sources: dict[str, list[str]] = {}
    for width, height in shapes:
        frame_set = default_frames(args.verify_steps, width, height, "resize")
        frames[(width, height)] = frame_set.frames[: max(args.verify_steps, 1)]
        sources[f"{width}x{height}"] = frame_set.sources
    reports = check_parity_shapes(model, path, frames, threads=args.threads or None, check=check)
    document: dict[str, Any] = {}
    for (width, height), report in reports.items():
        print(f"content shape {width}x{height}: {report.format()}")
        key = f"{width}x{height}"
        document[key] = {**report.to_dict(), "frames": sources[key]}
    return all(r.passed for r in reports.values()), document


def _verify_frames(args: argparse.Namespace, model: Any) -> FrameSet:
    """The frames ``--verify`` runs: ``--verify-frames`` or the default sequence, fitted to the
    model's input size and fit."""
    config = model.config
    size = (int(config.input_width), int(config.input_height), str(config.fit))
    if args.verify_frames:
        return parse_frame_spec(args.verify_frames, *size)
    return default_frames(args.verify_steps, *size)


def _refuse_with_qat(args: argparse.Namespace) -> None:
    """The option a QAT checkpoint's export does not take (``--int8``: it is int8 already).

    Raises:
        ExportError: saying what to do instead.
    """
    if args.int8:
        raise ExportError(
            "--int8 quantises an fp32 export after training; a QAT checkpoint exports as int8 "
            "itself (QDQ): drop --int8"
        )


def _qat_compare(args: argparse.Namespace, model: Any, path: Path, report: dict[str, Any]) -> None:
    """``--qat-compare``: lines and AUC of the int8 file against an fp32 file, then speed."""
    from model_export.quantize import compare_precision
    from model_export.speed import OnnxStepper, interleaved_ms_per_frame

    config = model.config
    size = (int(config.input_width), int(config.input_height), str(config.fit))
    evaluation = parse_frame_spec(args.eval_frames or args.calibration, *size, seed=1000)
    comparison = compare_precision(args.qat_compare, path, evaluation)
    print(f"int8 (QAT) vs {args.qat_compare} {_describe(comparison)}")
    speed: dict[str, dict[str, float]] = {}
    for batch in (1, 8):
        steppers = [
            OnnxStepper(args.qat_compare, batch, args.threads or None),
            OnnxStepper(path, batch, args.threads or None),
        ]
        fp32_ms, int8_ms = interleaved_ms_per_frame(steppers)
        speed[f"batch{batch}"] = {
            "fp32_ms": fp32_ms,
            "int8_ms": int8_ms,
            "speedup": fp32_ms / int8_ms,
        }
        print(
            f"  batch {batch}: fp32 {fp32_ms:.1f} ms/frame, int8 {int8_ms:.1f} (x{fp32_ms / int8_ms:.2f})"
        )
    qualifies = comparison.qualifies(INT8_MAX_AUC_CHANGE, INT8_MAX_MEAN_LE)
    print(
        f"int8 (QAT) {'qualifies' if qualifies else 'does NOT qualify'} (AUC within "
        f"{INT8_MAX_AUC_CHANGE} points of fp32, mean L_e vs fp32 <= {INT8_MAX_MEAN_LE})"
    )
    report["qat_vs_fp32"] = {
        "fp32": str(args.qat_compare),
        "comparison": comparison.to_dict(),
        "speed": speed,
        "qualifies": qualifies,
    }
    proto = onnx.load(str(path))
    meta = get_metadata(proto)
    metrics = dict(meta.metrics)
    metrics["int8_vs_fp32"] = {"comparison": comparison.to_dict(), "speed": speed}
    set_metadata(proto, dataclasses.replace(meta, metrics=metrics))
    onnx.save_model(proto, str(path))


def _triton(path: Path, repository: Path) -> Path:
    """``--triton-repo``: the Triton model folder of the file written."""
    from model_export.triton import write_triton_repository

    folder = write_triton_repository(path, repository)
    print(f"wrote Triton model {folder} (config.pbtxt, 1/model.onnx)")
    return folder


def _run_qat(
    args: argparse.Namespace, model: Any, metadata: Any, input_shape: InputShape | None
) -> int:
    """Export a QAT checkpoint as QDQ int8 (content-shaped under ``input_shape``), verify it and
    compare it; returns the exit status."""
    from model_export.qat import check_qat_parity, export_qat_step, int8_kernels

    shapes = verify_shapes(args, input_shape) if args.verify and input_shape else []
    path = export_qat_step(model, args.out, metadata, opset=args.opset, input_shape=input_shape)
    kernels = int8_kernels(path)
    print(
        f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB): {metadata.preset} QAT int8 (QDQ), "
        f"{metadata.input_width}x{metadata.input_height} {metadata.fit}, {len(metadata.states)} "
        f"state tensors, opset {args.opset}{_shaped(input_shape)}; onnxruntime runs "
        f"{kernels.qlinear_convs} convs as int8 (QLinearConv), {kernels.float_convs} fp32 "
        f"({len(kernels.float_trunk_convs)} of them in the trunk)"
    )
    report: dict[str, Any] = {
        "onnx": str(path),
        "metadata": json.loads(read_raw_metadata(path)),
        "int8_kernels": kernels.to_dict(),
    }
    status = 0
    if kernels.float_trunk_convs:
        print(
            f"{len(kernels.float_trunk_convs)} trunk convs stay fp32 in onnxruntime: "
            f"{', '.join(kernels.float_trunk_convs[:3])}",
            file=sys.stderr,
        )
        status = 1
    if args.verify:
        frames = _verify_frames(args, model)
        parity = check_qat_parity(
            model, path, frames.frames[: max(args.verify_steps, 1)], threads=args.threads or None
        )
        print(f"frames: {', '.join(frames.sources)}")
        print(parity.format())
        report["parity"] = {**parity.to_dict(), "frames": frames.sources}
        if not parity.passed:
            print("parity with the torch fake-quant model FAILED", file=sys.stderr)
            status = 1
        if shapes:
            passed, report["parity_shapes"] = _verify_content(
                args, model, path, shapes, check_qat_parity
            )
            if not passed:
                print("parity at a content shape FAILED", file=sys.stderr)
                status = 1
    if args.qat_compare:
        _qat_compare(args, model, path, report)
    if args.triton_repo:
        report["triton"] = str(_triton(path, args.triton_repo))
    report_path = args.report or path.with_name(f"{path.stem}.export.json")
    report_path.write_text(json.dumps(report, indent=2, default=str) + "\n")
    print(f"report: {report_path}")
    return status


def run(args: argparse.Namespace) -> int:
    """The verb's work; returns the exit status."""
    import torch

    if args.int8 and args.content_shaped:
        raise ExportError(
            "--int8 with --content-shaped is not supported yet: calibration and the int8 "
            "comparison run at one shape; quantise a fixed-shape export"
        )
    if args.threads:
        torch.set_num_threads(args.threads)
    model, training = _load_model(args)
    training["exporter"] = {"exporter": EXPORTER, "opset": args.opset, "torch": torch.__version__}
    metadata = build_metadata(model, training=training, metrics=metrics_summary(args.metrics_json))
    input_shape = input_shape_of(args, model, training.get("args", {}).get("content_shape"))
    if getattr(model.config, "qat", False):
        _refuse_with_qat(args)
        return _run_qat(args, model, metadata, input_shape)
    if args.qat_compare:
        raise ExportError(
            "--qat-compare compares a QAT checkpoint's int8 export; this checkpoint is not "
            "quantisation-aware (horizon train --qat makes one)"
        )
    shapes = verify_shapes(args, input_shape) if args.verify and input_shape else []
    path = export_step_onnx(
        model, args.out, metadata=metadata, opset=args.opset, input_shape=input_shape
    )
    report: dict[str, Any] = {
        "onnx": str(path),
        "metadata": json.loads(metadata_json(metadata, input_shape)),
    }
    print(
        f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB): {metadata.preset}, "
        f"{metadata.input_width}x{metadata.input_height} {metadata.fit}, "
        f"{len(metadata.states)} state tensors, opset {args.opset}{_shaped(input_shape)}"
    )
    status = 0
    if args.verify:
        frames = _verify_frames(args, model)
        parity = check_parity(
            model, path, frames.frames[: max(args.verify_steps, 1)], threads=args.threads or None
        )
        print(f"frames: {', '.join(frames.sources)}")
        print(parity.format())
        report["parity"] = {**parity.to_dict(), "frames": frames.sources}
        if not parity.passed:
            status = 1
        if input_shape is not None:
            passed, report["parity_shapes"] = _verify_content(args, model, path, shapes)
            if not passed:
                status = 1
    if args.int8:
        _int8(args, model, report)
    if args.triton_repo:
        report["triton"] = str(_triton(path, args.triton_repo))
    report_path = args.report or path.with_name(f"{path.stem}.export.json")
    report_path.write_text(json.dumps(report, indent=2, default=str) + "\n")
    print(f"report: {report_path}")
    if status and args.verify:
        print(f"parity FAILED (tolerance {FP32_TOLERANCE:g})", file=sys.stderr)
    return status


def main(argv: list[str]) -> int:
    from horizon.model_metadata import MetadataError
    from horizon.models.errors import ModelError
    from model_export.quantize import QuantizationError
    from model_export.triton import TritonError

    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except (
        ExportError,
        FrameSpecError,
        MetadataError,
        ModelError,
        QuantizationError,
        TritonError,
    ) as exc:
        print(f"horizon export: {exc}", file=sys.stderr)
        return 2
