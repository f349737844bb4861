"""Stream labelled sequences through the service's own per-frame path and score its lines.

Each sequence runs through a fresh :class:`service.stream.StreamState` (the served model
``models/default.onnx`` by default, the service's default smoothing and calibration) exactly as a
websocket stream would (:func:`service.stream.process_frame`; PNG frames decode losslessly), and the
raw, smoothed and calibrated lines are scored against the labels: AUC, A_TV, mean border bias, and
the frames until the mount's sd is under 0.5 degrees. The stream runs with ``calibration.edges``
and ``calibration.motion`` on (the service's defaults): its calibrated line is
``calibrated+edges+motion``; ``calibrated`` is the mount estimator of the same stream's raw lines
alone and ``calibrated+edges`` of those lines turned by the frame's edges, each stepped beside it
exactly as a stream with edges (motion) off steps it. ``--intrinsics labels`` sends each sequence's
own K (a client that knows its camera); the default is the service's default intrinsics. A
content-shaped model works too: each sequence's stream chooses its input shape at its first frame,
as the service's does (:meth:`service.stream.StreamState.for_engine`), and the row says which.

Usage: python docs/results/calibration/service_check.py DATASET... [--model models/default.onnx]
    [--intrinsics default|labels]
(a DATASET is a sequence folder or a folder of them in the label format, e.g. what ``horizon data kitti``
writes; docs/results/build_data.sh builds every set of the campaign.)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from horizon.calibration import CalibrationParams, CalibrationState, calibrated_line, step
from horizon.data.labels import read_labels
from horizon.edges import find_segments, refine
from horizon.geometry import Pose, max_horizon_error, up_from_horizon
from horizon.metrics import average_total_variation, horizon_auc
from service.engine import Engine
from service.stream import StreamState, process_frame


def sequences(dataset: Path) -> list[Path]:
    """The sequence folders of a dataset (or the dataset itself, when it is one sequence)."""
    if (dataset / "labels.jsonl").is_file():
        return [dataset]
    return sorted(p for p in dataset.iterdir() if (p / "labels.jsonl").is_file())


def score(dataset: Path, engine: Engine, own_intrinsics: bool) -> dict[str, object]:
    errors: dict[str, list[list[float]]] = {
        "raw": [],
        "smoothed": [],
        "calibrated": [],
        "calibrated+edges": [],
        "calibrated+edges+motion": [],
    }
    bias: dict[str, list[float]] = {name: [] for name in errors}
    settle: list[int | None] = []
    input_sizes: list[tuple[int, int]] = []  # content-shaped models: each sequence's input shape
    for folder in sequences(dataset):
        labels = read_labels(folder)
        stream = StreamState.for_engine(engine, folder.name, "", calibration=CalibrationParams())
        if own_intrinsics:
            stream.configure(intrinsics=labels[0].intrinsics)
        per: dict[str, list[float]] = {name: [] for name in errors}
        plain = turned = CalibrationState.start(CalibrationParams())
        settled = None
        for index, label in enumerate(labels):
            bgr = cv2.imread(str(folder / label.image), cv2.IMREAD_COLOR)
            if bgr is None:
                raise SystemExit(f"{folder / label.image}: not an image")
            rgb = np.ascontiguousarray(bgr[:, :, ::-1], dtype=np.uint8)
            estimate = process_frame(engine, stream, rgb)
            mount = estimate.mount
            assert mount is not None and estimate.calibrated is not None
            k = estimate.intrinsics
            measured = Pose.from_up(up_from_horizon(estimate.raw, k))
            plain, plain_pose = step(plain, measured.roll_deg, measured.pitch_deg)
            plain_line = calibrated_line(plain_pose, k, estimate.width, estimate.height)
            # the line the stream's mount would learn from with motion off (PNG frames decode
            # whole, so these are the decode pool's segments)
            edge_line = refine(estimate.raw, k, find_segments(rgb)).horizon
            measured = Pose.from_up(up_from_horizon(edge_line, k))
            turned, turned_pose = step(turned, measured.roll_deg, measured.pitch_deg)
            turned_line = calibrated_line(turned_pose, k, estimate.width, estimate.height)
            if settled is None and max(mount.mount_roll_sd_deg, mount.mount_pitch_sd_deg) < 0.5:
                settled = index + 1
            truth = label.horizon
            for name, line in (
                ("raw", estimate.raw),
                ("smoothed", estimate.smoothed),
                ("calibrated", plain_line),
                ("calibrated+edges", turned_line),
                ("calibrated+edges+motion", estimate.calibrated),
            ):
                per[name].append(max_horizon_error(line, truth))
                bias[name].append(
                    0.5 * ((line.y_left - truth.y_left) + (line.y_right - truth.y_right))
                )
        for name in errors:
            errors[name].append(per[name])
        settle.append(settled)
        if stream.input_shape is not None:
            input_sizes.append(stream.input_shape)
    return {
        name: {
            "auc": 100 * horizon_auc([e for s in seqs for e in s]),
            "atv": 1000 * average_total_variation(seqs),
            "bias_px": float(np.mean(bias[name])),
        }
        for name, seqs in errors.items()
    } | {"settle_frames": settle, "input_sizes": input_sizes}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", type=Path, nargs="+")
    parser.add_argument("--model", type=Path, default=Path("models/default.onnx"))
    parser.add_argument("--intrinsics", choices=("default", "labels"), default="default")
    args = parser.parse_args()
    engine = Engine(args.model)
    for dataset in args.datasets:
        row = score(dataset, engine, args.intrinsics == "labels")
        cells = "  ".join(
            f"{m} {row[m]['auc']:.2f}/{row[m]['atv']:.2f}/{row[m]['bias_px']:+.2f}"  # type: ignore[index]
            for m in (
                "raw",
                "smoothed",
                "calibrated",
                "calibrated+edges",
                "calibrated+edges+motion",
            )
        )
        settled = [f for f in row["settle_frames"] if f is not None]  # type: ignore[attr-defined]
        span = f"{min(settled)}-{max(settled)}" if settled else "never"
        sizes = sorted(set(row["input_sizes"]))  # type: ignore[call-overload]
        served = f"  input {' '.join(f'{w}x{h}' for w, h in sizes)}" if sizes else ""
        print(f"{dataset.name:24s} AUC/A_TV/bias px: {cells}  settle {span}{served}", flush=True)


if __name__ == "__main__":
    main()
