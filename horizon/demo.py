"""``horizon demo`` (``make demo``): the product end to end on one machine, in a few minutes.

1. Render a synthetic dashcam clip with exact ground truth (:mod:`horizon.data.synth`: about 20 s at
   25 fps, 640x360) and encode it as H.264; cached under ``data_cache/demo`` for the next run.
2. Start the service (``horizon serve``, a subprocess on a free loopback port) with the shipped model
   ``models/default.onnx``.
3. Stream the clip through ``horizon stream`` (the same code, :func:`clients.stream.run`): an
   annotated video, the results, the trajectory plot, and the metrics against the clip's truth next
   to the training-mean baseline (``training.train_mean`` of the model's metadata, as
   ``horizon export`` writes it) and the mount prior.
4. When ``../shared/data`` is there, also stream the real KITTI drive 0005 (paper format, 625x190,
   with its OXTS ground truth) and the unlabelled dashcam clip (steadiness and latency only).
5. Stop the service and print where everything is: ``demo_out/annotated.mp4``, ``results.jsonl``,
   ``trajectory.png``, ``metrics.json`` (and ``demo_out/kitti_0005/``, ``demo_out/dashcam/``).

No torch is imported: the service runs the ONNX model with onnxruntime.
"""

from __future__ import annotations

import argparse
import contextlib
import json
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
DASHCAM_CLIP = Path("dashcam") / "solidWhiteRight.mp4"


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


# -- the synthetic clip ---------------------------------------------------------------------------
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
        f"{fps:g} fps (about {frames * 0.3 / 60:.0f} min on one core; cached for the next run)"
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


# -- the service ----------------------------------------------------------------------------------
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


# -- streaming ------------------------------------------------------------------------------------
def stream(
    source: Path, out_dir: Path, url: str, labels: Path | None = None, fps: float | None = None
) -> dict[str, Any]:
    """``horizon stream SOURCE`` with every output into ``out_dir``; returns its report."""
    from clients.stream import build_parser, run

    argv = [str(source), "--url", url, "--out", str(out_dir / "annotated.mp4")]
    argv += ["--jsonl", str(out_dir / "results.jsonl"), "--plot", str(out_dir / "trajectory.png")]
    if labels is not None:
        argv += ["--labels", str(labels)]
    if fps is not None:
        argv += ["--fps", str(fps)]
    log("horizon stream " + " ".join(argv))
    report: dict[str, Any] = run(build_parser().parse_args(argv))
    return report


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


def baselines(labels_path: Path, mean: tuple[float, float] | None) -> dict[str, Any]:
    """Training-mean (when the model's metadata has it) and mount-prior scores on the labels."""
    from clients.evaluation import baseline_scores, load_labels

    labels = load_labels(labels_path)
    out: dict[str, Any] = {"mount_prior": baseline_scores(labels)}
    if mean is not None:
        out["training_mean"] = baseline_scores(labels, *mean)
    return out


def _row(name: str, scores: dict[str, Any]) -> str:
    return (
        f"  {name:22s} AUC {100 * scores['auc']:6.2f}%   A_TV {scores['a_tv']:.5f}   "
        f"MSE {scores['mse']:.6f}"
    )


def print_table(title: str, entry: dict[str, Any]) -> None:
    print(f"\n{title}")
    metrics = entry.get("model_metrics")
    if metrics:
        print(_row("model (raw)", metrics["raw"]))
        print(_row("model (smoothed)", metrics["smoothed"]))
    for name, scores in entry.get("baselines", {}).items():
        print(_row(name.replace("_", " "), scores))
    latency = entry["stream"]["latency_ms"]
    print(
        f"  {entry['stream']['answered']} frames answered at {entry['stream']['fps']} frames/s; "
        f"latency p50 {latency['p50']} ms, p95 {latency['p95']} ms"
    )


def write_docs_figures(out: Path, docs: Path, at_s: float, fps: float) -> None:
    """A small frame of the annotated video and the trajectory plot, for the README."""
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
        "--shared-data",
        type=Path,
        default=Path(os.environ.get("HORIZON_SHARED_DATA", "../shared/data")),
        help="real data (KITTI raw, the dashcam clip); skipped when absent",
    )
    parser.add_argument(
        "--no-real", action="store_true", help="skip the real KITTI and dashcam data"
    )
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
    folder, clip, fps = render_clip(args.cache, args.seconds, args.seed, args.index)
    labels = folder / "labels.jsonl"
    report: dict[str, Any] = {}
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
        synthetic = stream(clip, out, service.ws_url, labels)
        report["synthetic"] = {
            "clip": {
                "path": str(clip),
                "labels": str(labels),
                "fps": fps,
                "seed": args.seed,
                "index": args.index,
                "size": list(SYNTH_SIZE),
            },
            "stream": synthetic["summary"],
            "model_metrics": synthetic["metrics"],
            "baselines": baselines(labels, mean),
        }
        shared: Path = args.shared_data
        if not args.no_real and shared.is_dir():
            kitti = kitti_sequence(shared, args.cache)
            if kitti is not None:
                entry = stream(kitti, out / "kitti_0005", service.ws_url, kitti / "labels.jsonl")
                report["kitti_0005"] = {
                    "frames": str(kitti),
                    "stream": entry["summary"],
                    "model_metrics": entry["metrics"],
                    "baselines": baselines(kitti / "labels.jsonl", mean),
                }
            dashcam = shared / DASHCAM_CLIP
            if dashcam.is_file():
                from clients.evaluation import steadiness
                from clients.results import read_results

                entry = stream(dashcam, out / "dashcam", service.ws_url)
                results = read_results(out / "dashcam" / "results.jsonl")
                report["dashcam"] = {
                    "clip": str(dashcam),
                    "stream": entry["summary"],
                    "steadiness": steadiness(results),
                }
        elif not args.no_real:
            log(f"{shared} is absent: skipping the real KITTI and dashcam data")
    report["seconds"] = round(time.monotonic() - start, 1)
    (out / "metrics.json").write_text(json.dumps(report, indent=2) + "\n")
    if args.docs is not None:
        write_docs_figures(out, args.docs, at_s=min(10.0, args.seconds / 2), fps=fps)

    print_table(
        f"synthetic clip ({clip.name}, {fps:g} fps, vs its exact ground truth)", report["synthetic"]
    )
    if "kitti_0005" in report:
        print_table(
            "KITTI drive 0005 (real, OXTS ground truth, paper format)", report["kitti_0005"]
        )
    if "dashcam" in report:
        steady = report["dashcam"]["steadiness"]
        print("\ndashcam clip (real, no labels)")
        for name in ("raw", "smoothed"):
            if name in steady:
                s = steady[name]
                print(
                    f"  {name:9s} frame-to-frame change: offset {s['mean_abs_change_offset']:.4f} "
                    f"of the height, slope {s['mean_abs_change_slope_deg']:.3f} deg"
                )
        latency = report["dashcam"]["stream"]["latency_ms"]
        print(f"  latency p50 {latency['p50']} ms, p95 {latency['p95']} ms")
    print(f"\nDone in {report['seconds']:.0f} s. Outputs in {out}/:")
    for name in ("annotated.mp4", "results.jsonl", "trajectory.png", "metrics.json"):
        print(f"  {out / name}")
    for sub in ("kitti_0005", "dashcam"):
        if (out / sub).is_dir():
            print(f"  {out / sub}/ (annotated.mp4, results.jsonl, trajectory.png)")
    return report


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
