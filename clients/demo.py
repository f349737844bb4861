"""``make demo`` (also ``horizon demo``): the product end to end on one machine, in a few minutes.

It starts the service (``horizon serve``, a subprocess on a free loopback port) with the shipped
model ``models/default.onnx`` and streams up to three parts through ``horizon stream`` (the same
code, :func:`clients.stream.run`), each into its own folder of ``--out``:

1. ``synthetic/``: a synthetic drive with exact ground truth (:mod:`horizon.data.synth`: 20 s at
   25 fps, 640x360, rendered once and cached under ``data_cache/demo``): AUC, A_TV and MSE next to
   the training-mean baseline (``training.train_mean`` of the model's metadata) and the mount prior.
2. ``dashcam/``: the real dashcam clip committed in ``assets/dashcam`` (MIT; 960x540, 25 fps, 221
   frames). It has no labels and no calibration: the service's default intrinsics are assumed (60
   degrees horizontal field of view, principal point at the centre), which moves roll and pitch but
   not the line. It is judged by figures that need no labels: the A_TV of the estimate itself and
   the distance between the line and the lane lines' vanishing point (:mod:`clients.lanes`).
3. ``kitti_0005/``: when ``../shared/data`` is there, the real KITTI drive 0005 (paper format,
   625x190, with its OXTS ground truth).

Each folder gets ``annotated.mp4``, ``results.jsonl`` and ``trajectory.png``; ``metrics.json`` holds
every number, and the printed summary says which parts ran and what each number means. No torch is
imported: the service runs the ONNX model with onnxruntime. The demo sits above what it uses (the
library's data builders, the service process, the clients); nothing in ``horizon/`` or
``service/`` imports it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from service.process import ServiceProcess, ServiceStartError

DEFAULT_MODEL = Path("models/default.onnx")
SYNTH_SEED, SYNTH_INDEX = 2026, 6  # a rural drive at 25 fps with roll -3..1 deg, pitch -6..1 deg
SYNTH_SIZE = (640, 360)
KITTI_DRIVE = ("2011_09_26", "2011_09_26_drive_0005_sync")
DASHCAM_ASSET = Path(__file__).resolve().parents[1] / "assets" / "dashcam" / "solidWhiteRight.mp4"
DASHCAM_SHARED = Path("dashcam") / "solidWhiteRight.mp4"  # the same clip in ../shared/data
PARTS = ("synthetic", "dashcam", "kitti_0005")

LEGEND = """\
What the numbers mean
  AUC      area under the cumulative curve of L_e (the largest vertical distance between estimate
           and truth at the left and right image borders, over the image height), cut at 0.25;
           higher is better, 100 % is perfect.
  A_TV     mean |d L_e / dt| over the frames: how much the error jitters; lower is steadier.
  MSE      mean of L_e squared.
  training mean / mount prior  the same scores of a constant line: the model's training-label mean,
           or the level line through the principal point. A model should beat both.
  A_TV of the estimate (no labels)  mean over frames of the larger |d y / dt| of the line's two
           border heights, over the height. For a camera whose true horizon stands still it bounds
           A_TV from above; on a moving camera it includes the true horizon's own motion (the
           'truth' value, where labels exist, says how much that is).
  lane point - line (no labels)  signed vertical distance from the lane lines' vanishing point to
           the line, over the height (+: the point is below). On a level straight road the point lies
           on the horizon; a grade of g degrees puts it about f*tan(g) px off (about 15 px, 0.027 of
           the height, per degree on the dashcam clip at the assumed 60-degree field of view), so
           it mixes the estimate's error with the road's slope; 'truth' (where labels exist) shows
           how far it lies from the true horizon."""


class DemoError(RuntimeError):
    """The demo cannot run (no model, the service does not start, ...); the message says why."""


def log(text: str) -> None:
    print(f"[demo] {text}", flush=True)


# -- the model ------------------------------------------------------------------------------------
def resolve_model(requested: Path | None, models_dir: Path = Path("models")) -> Path:
    """The model to serve: the one asked for, else ``models/default.onnx``, else the newest ONNX."""
    if requested is not None:
        if not requested.is_file():
            raise DemoError(f"--model {requested}: no such file")
        return requested
    default = models_dir / DEFAULT_MODEL.name
    if default.is_file():
        return default
    candidates = sorted(models_dir.glob("*.onnx"), key=lambda p: p.stat().st_mtime)
    if candidates:
        log(f"{default} is missing; falling back to the newest ONNX model: {candidates[-1]}")
        return candidates[-1]
    raise DemoError(
        f"no model to serve: {default} is missing and {models_dir}/ holds no .onnx file. "
        "Train and export one (`horizon train ...`, `horizon export ... --out models/default.onnx`) "
        "or pass --model PATH."
    )


def training_mean(training: dict[str, Any]) -> tuple[float, float] | None:
    """The mean normalised ``(offset, slope)`` of the training labels, from the model's metadata.

    ``horizon export`` stores the checkpoint's ``train_mean`` (``{"offset", "slope", "n_labels"}``,
    :class:`horizon.baselines.TrainingMean`); ``mean_offset``/``mean_slope`` are read as well.
    """
    mean = training.get("train_mean")
    if isinstance(mean, dict) and "offset" in mean and "slope" in mean:
        return float(mean["offset"]), float(mean["slope"])
    if "mean_offset" in training and "mean_slope" in training:
        return float(training["mean_offset"]), float(training["mean_slope"])
    return None


# -- the clips ------------------------------------------------------------------------------------
def render_clip(cache: Path, seconds: float, seed: int, index: int) -> tuple[Path, Path, float]:
    """Render (or reuse) the synthetic clip; returns ``(sequence folder, clip.mp4, fps)``."""
    import cv2
    import numpy as np

    from clients.annotate import VideoWriter
    from horizon.data.labels import LABELS_FILE, read_labels
    from horizon.data.synth import plan_sequence, write_sequence

    fps = plan_sequence(index, 1, seed, SYNTH_SIZE).fps
    frames = max(1, round(seconds * fps))
    root = cache / f"synth_seed{seed}_i{index}_{frames}f"
    clip = root / "clip.mp4"
    folder = root / f"synth_s{index:04d}"
    if (folder / LABELS_FILE).is_file() and clip.is_file():
        log(f"reusing the rendered clip {clip} ({frames} frames at {fps:g} fps)")
        return folder, clip, fps
    log(
        f"rendering a synthetic drive: {frames} frames of {SYNTH_SIZE[0]}x{SYNTH_SIZE[1]} at "
        f"{fps:g} fps (cached for the next run)"
    )
    start = time.monotonic()
    folder = write_sequence(plan_sequence(index, frames, seed, SYNTH_SIZE), root)
    labels = read_labels(folder)
    tmp = clip.with_suffix(".tmp.mp4")
    with VideoWriter(tmp, fps, crf=18) as writer:
        for label in labels:
            image = cv2.imread(str(folder / label.image), cv2.IMREAD_COLOR)
            if image is None:
                raise DemoError(f"{folder / label.image}: cannot read the rendered frame")
            writer.write(np.asarray(image, dtype=np.uint8))
    os.replace(tmp, clip)
    log(f"rendered and encoded {clip} in {time.monotonic() - start:.0f} s")
    return folder, clip, fps


def dashcam_clip(requested: Path | None, shared: Path) -> Path | None:
    """The dashcam clip: the one asked for, else the committed asset, else ``../shared``'s copy."""
    if requested is not None:
        if not requested.is_file():
            raise DemoError(f"--dashcam {requested}: no such file")
        return requested
    for candidate in (DASHCAM_ASSET, shared / DASHCAM_SHARED):
        if candidate.is_file():
            return candidate
    return None


def kitti_sequence(shared: Path, cache: Path) -> Path | None:
    """Drive 0005 in the paper's format (625x190) with labels, built once into ``cache``."""
    from horizon.data.kitti import Calibration, PaperFormat, build_drive
    from horizon.data.labels import LABELS_FILE

    date_dir = shared / "kitti_raw" / KITTI_DRIVE[0]
    drive = date_dir / KITTI_DRIVE[1]
    if not drive.is_dir():
        return None
    out = cache / "kitti_0005"
    if not (out / LABELS_FILE).is_file():
        log(f"building KITTI drive 0005 frames and ground truth from {drive}")
        tmp = cache / ".kitti_0005.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        build_drive(drive, Calibration.from_folder(date_dir), tmp, "kitti_0005", PaperFormat())
        shutil.rmtree(out, ignore_errors=True)
        os.replace(tmp, out)
    return out


# -- the service and the streams ------------------------------------------------------------------
@contextlib.contextmanager
def running_service(model: Path, log_path: Path, threads: int = 0) -> Iterator[ServiceProcess]:
    """``horizon serve`` on a free loopback port for the demo's clients; stopped (drained) after."""
    service = ServiceProcess(model, log_path=log_path, threads=threads)
    try:
        service.start()
    except ServiceStartError as exc:
        raise DemoError(f"{exc}\n(log: {log_path})") from exc
    log(f"started `horizon serve --model {model} --port {service.port}` (log: {log_path})")
    try:
        yield service
    finally:
        service.stop()
        log("stopped the service")


def stream(
    source: Path,
    out_dir: Path,
    url: str,
    labels: Path | None = None,
    max_frames: int | None = None,
) -> dict[str, Any]:
    """``horizon stream SOURCE --lanes`` with every output into ``out_dir``; returns its report."""
    from clients.stream import build_parser, run

    argv = [str(source), "--url", url, "--out", str(out_dir / "annotated.mp4"), "--lanes"]
    argv += ["--jsonl", str(out_dir / "results.jsonl"), "--plot", str(out_dir / "trajectory.png")]
    if labels is not None:
        argv += ["--labels", str(labels)]
    if max_frames is not None:
        argv += ["--max-frames", str(max_frames)]
    log("horizon stream " + " ".join(argv))
    report: dict[str, Any] = run(build_parser().parse_args(argv))
    return report


def steadiness_entry(out_dir: Path, labels: Path | None) -> dict[str, Any]:
    """Label-free steadiness of a streamed part (and of its truth, when labelled)."""
    from clients.evaluation import load_labels, steadiness, truth_a_tv
    from clients.results import read_results

    results = read_results(out_dir / "results.jsonl")
    entry = steadiness(results)
    if labels is not None:
        frames = {r.source_frame for r in results if r.ok}
        truth = [label.horizon for i, label in enumerate(load_labels(labels)) if i in frames]
        entry["truth"] = {"a_tv": truth_a_tv(truth)}
    return entry


def baselines(labels_path: Path, mean: tuple[float, float] | None) -> dict[str, Any]:
    """Training-mean (when the model's metadata has it) and mount-prior scores on the labels."""
    from clients.evaluation import baseline_scores, load_labels

    labels = load_labels(labels_path)
    out: dict[str, Any] = {"mount_prior": baseline_scores(labels)}
    if mean is not None:
        out["training_mean"] = baseline_scores(labels, *mean)
    return out


def run_part(
    source: Path,
    out_dir: Path,
    url: str,
    labels: Path | None,
    mean: tuple[float, float] | None,
    max_frames: int | None = None,
) -> dict[str, Any]:
    """Stream one part and collect its numbers (see :data:`LEGEND`)."""
    report = stream(source, out_dir, url, labels, max_frames)
    entry: dict[str, Any] = {"source": str(source), "stream": report["summary"]}
    if "metrics" in report:
        entry["model_metrics"] = report["metrics"]
    if labels is not None:
        entry["baselines"] = baselines(labels, mean)
    entry["steadiness"] = steadiness_entry(out_dir, labels)
    entry["lanes"] = report.get("lanes", {})
    return entry


# -- the printed summary --------------------------------------------------------------------------
def _row(name: str, scores: dict[str, Any]) -> str:
    return (
        f"  {name:22s} AUC {100 * scores['auc']:6.2f}%   A_TV {scores['a_tv']:.5f}   "
        f"MSE {scores['mse']:.6f}"
    )


def _number(value: Any, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return f"{value:.{digits}f}"


def print_part(title: str, entry: dict[str, Any]) -> None:
    print(f"\n{title}")
    metrics = entry.get("model_metrics")
    if metrics:
        print(_row("model (raw)", metrics["raw"]))
        print(_row("model (smoothed)", metrics["smoothed"]))
        if "calibrated" in metrics:
            print(_row("model (calibrated)", metrics["calibrated"]))
    for name, scores in entry.get("baselines", {}).items():
        print(_row(name.replace("_", " "), scores))
    steady = entry.get("steadiness", {})
    values = [
        f"{name} {_number(steady[name].get('a_tv'))}"
        for name in ("raw", "smoothed", "calibrated", "truth")
        if name in steady
    ]
    if values:
        print("  A_TV of the estimate (no labels): " + ", ".join(values))
    lanes = entry.get("lanes", {})
    if lanes:
        answered = entry["stream"]["answered"]
        print(f"  lane point found in {lanes.get('frames_with_point', 0)} of {answered} frames")
        if "note" in lanes:
            print(f"    ({lanes['note']})")
        for name in ("smoothed", "raw", "truth"):
            stats = lanes.get(name)
            if stats:
                print(
                    f"    lane point - {name:8s} line: median {stats['median']:+.4f}, "
                    f"median |.| {stats['median_abs']:.4f} ({stats['median_abs_px']:.1f} px), "
                    f"p90 |.| {stats['p90_abs']:.4f}"
                )
    summary = entry["stream"]
    latency = summary["latency_ms"]
    print(
        f"  {summary['answered']} frames answered at {summary['fps']} frames/s; "
        f"round trip p50 {latency['p50']} ms, p95 {latency['p95']} ms"
    )


def write_docs_figures(out: Path, docs: Path, at_s: float, fps: float) -> None:
    """A small frame of the synthetic part's annotated video and its trajectory plot."""
    import av
    import cv2

    docs.mkdir(parents=True, exist_ok=True)
    wanted = int(at_s * fps)
    with av.open(str(out / "annotated.mp4")) as container:
        for index, frame in enumerate(container.decode(video=0)):
            if index == wanted:
                image = frame.to_ndarray(format="bgr24")
                break
        else:
            raise DemoError(f"{out / 'annotated.mp4'} has fewer than {wanted + 1} frames")
    # A 128-colour palette keeps the committed PNG near 100 kB and the readout sharp.
    from PIL import Image

    rgb = Image.fromarray(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
    palette = rgb.quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    palette.save(docs / "demo_frame.png", optimize=True)
    shutil.copy2(out / "trajectory.png", docs / "demo_trajectory.png")
    log(f"wrote {docs / 'demo_frame.png'} and {docs / 'demo_trajectory.png'}")


# -- the whole demo -------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="horizon demo", description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--model", type=Path, help="ONNX model (default: models/default.onnx)")
    parser.add_argument("--out", type=Path, default=Path("demo_out"), help="output folder")
    parser.add_argument("--cache", type=Path, default=Path("data_cache/demo"), help="clip cache")
    parser.add_argument("--seconds", type=float, default=20.0, help="length of the synthetic clip")
    parser.add_argument("--seed", type=int, default=SYNTH_SEED, help="synthetic data seed")
    parser.add_argument("--index", type=int, default=SYNTH_INDEX, help="synthetic sequence index")
    parser.add_argument(
        "--dashcam", type=Path, help=f"the real clip to stream (default: {DASHCAM_ASSET.name})"
    )
    parser.add_argument("--dashcam-frames", type=int, help="stream only this many dashcam frames")
    parser.add_argument("--no-dashcam", action="store_true", help="skip the dashcam clip")
    parser.add_argument(
        "--shared-data",
        type=Path,
        default=Path(os.environ.get("HORIZON_SHARED_DATA", "../shared/data")),
        help="real data with labels (KITTI raw); skipped when absent",
    )
    parser.add_argument("--no-real", action="store_true", help="skip the KITTI part")
    parser.add_argument("--threads", type=int, default=0, help="onnxruntime threads (0: default)")
    parser.add_argument(
        "--docs", type=Path, help="also write demo_frame.png, demo_trajectory.png here"
    )
    return parser


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the demo; returns what it writes to ``metrics.json``."""
    start = time.monotonic()
    model = resolve_model(args.model)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    shared: Path = args.shared_data
    dashcam = None if args.no_dashcam else dashcam_clip(args.dashcam, shared)
    folder, clip, fps = render_clip(args.cache, args.seconds, args.seed, args.index)
    labels = folder / "labels.jsonl"
    report: dict[str, Any] = {"parts": {}}
    parts: dict[str, str] = report["parts"]
    with running_service(model, out / "server.log", args.threads) as service:
        info = service.model_info()
        mean = training_mean(dict(info.get("metadata", {}).get("training") or {}))
        report["model"] = {
            "file": str(model),
            "preset": info.get("preset"),
            "sha256": info.get("sha256"),
            "input": [info.get("input_width"), info.get("input_height")],
            "training_mean": None if mean is None else {"offset": mean[0], "slope": mean[1]},
        }
        if mean is None:
            log("the model's metadata has no training mean (training.train_mean): no such row")

        synthetic = run_part(clip, out / "synthetic", service.ws_url, labels, mean)
        synthetic["clip"] = {"labels": str(labels), "fps": fps, "seed": args.seed}
        synthetic["clip"] |= {"index": args.index, "size": list(SYNTH_SIZE)}
        report["synthetic"] = synthetic
        parts["synthetic"] = f"ran: {clip} ({synthetic['stream']['answered']} frames)"

        if dashcam is None:
            parts["dashcam"] = "skipped: --no-dashcam" if args.no_dashcam else "skipped: no clip"
        else:
            entry = run_part(
                dashcam, out / "dashcam", service.ws_url, None, mean, args.dashcam_frames
            )
            entry["intrinsics"] = (
                "unknown; the service's default assumed: square pixels, principal point at the "
                "centre, 60 degrees horizontal field of view (only roll and pitch depend on it)"
            )
            report["dashcam"] = entry
            parts["dashcam"] = f"ran: {dashcam} ({entry['stream']['answered']} frames, no labels)"

        kitti = None
        if args.no_real:
            parts["kitti_0005"] = "skipped: --no-real"
        elif not shared.is_dir():
            parts["kitti_0005"] = f"skipped: {shared} is absent"
        else:
            kitti = kitti_sequence(shared, args.cache)
            if kitti is None:
                parts["kitti_0005"] = f"skipped: no {KITTI_DRIVE[1]} under {shared}"
        if kitti is not None:
            kitti_labels = kitti / "labels.jsonl"
            entry = run_part(kitti, out / "kitti_0005", service.ws_url, kitti_labels, mean)
            report["kitti_0005"] = entry
            parts["kitti_0005"] = f"ran: {kitti} ({entry['stream']['answered']} frames)"
    report["seconds"] = round(time.monotonic() - start, 1)
    (out / "metrics.json").write_text(json.dumps(report, indent=2) + "\n")
    if args.docs is not None:
        write_docs_figures(out / "synthetic", args.docs, at_s=min(10.0, args.seconds / 2), fps=fps)
    print_summary(report, out)
    return report


def print_summary(report: dict[str, Any], out: Path) -> None:
    titles = {
        "synthetic": "synthetic drive (rendered, exact ground truth)",
        "dashcam": "dashcam clip (real, no labels; intrinsics assumed: 60-degree field of view)",
        "kitti_0005": "KITTI drive 0005 (real, OXTS ground truth, paper format 625x190)",
    }
    print("\nParts")
    for name in PARTS:
        print(f"  {name:11s} {report['parts'].get(name, 'skipped')}")
    for name in PARTS:
        if name in report:
            print_part(titles[name], report[name])
    print(f"\n{LEGEND}")
    print(f"\nDone in {report['seconds']:.0f} s. Outputs in {out}/: metrics.json, server.log, and")
    for name in PARTS:
        if name in report:
            print(f"  {out / name}/ (annotated.mp4, results.jsonl, trajectory.png)")


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    try:
        run(args)
    except DemoError as exc:
        print(f"horizon demo: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("horizon demo: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
