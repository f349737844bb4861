"""``horizon stream SOURCE``: stream a video, a folder of images or a camera to the service.

Frames are JPEG-encoded and sent over the websocket with at most ``--window`` unanswered; the
connection is resumed when it drops. Outputs: an annotated H.264 video (``--out``), the service's
answers one JSON object per line (``--jsonl``), a plot of offset and slope over time (``--plot``),
and with ``--labels`` the metrics against the ground truth; with ``--lanes`` the lane lines'
vanishing point of every frame (:mod:`clients.lanes`), drawn, plotted and compared with the
estimates. The service learns the camera's mount as the stream runs (``--no-calibration``: off;
``--mount``: start from a known one): the progress bar and the summary show its state
(``calibrating`` / ``calibrated``, the mount and its spread), the plot the calibrated line. A summary
(frames sent, answered, dropped, latency percentiles) ends every run.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import os
import sys
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from clients.evaluation import evaluate, format_scores, load_labels
from clients.lanes import LanePoint, format_lane_report, lane_report, lane_vanishing_point
from clients.results import FrameResult, write_results
from clients.session import SessionOptions, StreamError, StreamSession
from clients.sources import DEFAULT_FOLDER_FPS, Frame, SourceError, latest_only, open_source
from horizon.data.labels import DatasetError, FrameLabel
from horizon.geometry import GeometryError, Intrinsics


def parse_intrinsics(text: str) -> Intrinsics:
    """``"fx,fy,cx,cy"`` in pixels of the frames sent."""
    try:
        fx, fy, cx, cy = (float(v) for v in text.split(","))
        return Intrinsics(fx, fy, cx, cy)
    except (ValueError, GeometryError) as exc:
        raise argparse.ArgumentTypeError(
            f"--intrinsics wants four numbers fx,fy,cx,cy (pixels), got {text!r}: {exc}"
        ) from exc


def parse_mount(text: str) -> dict[str, float]:
    """``"roll,pitch[,sd]"`` in degrees: a known mount for the service's estimate to start from."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (2, 3):
        raise argparse.ArgumentTypeError(
            f"--mount wants roll,pitch or roll,pitch,sd in degrees, got {text!r}"
        )
    mount = {"roll_deg": values[0], "pitch_deg": values[1]}
    if len(values) == 3:
        mount["sd_deg"] = values[2]
    return mount


def calibration_option(args: argparse.Namespace) -> dict[str, Any] | None:
    """The ``start`` message's ``calibration`` from the command line (None: the service's)."""
    if args.no_calibration:
        return {"enabled": False}
    option: dict[str, Any] = {}
    if args.calibration_time_constant is not None:
        option["time_constant_frames"] = args.calibration_time_constant
    if args.mount is not None:
        option["mount"] = args.mount
    if args.no_edges:
        option["edges"] = False
    if args.no_motion:
        option["motion"] = False
    return option or None


def format_mount(message: dict[str, Any]) -> str | None:
    """One line of a ``horizon`` answer's ``mount``: status, roll and pitch with their sds."""
    mount = message.get("mount")
    if not mount:
        return None
    return (
        f"{mount['status']} roll {mount['roll_deg']:+.2f}±{mount['roll_sd_deg']:.2f}° "
        f"pitch {mount['pitch_deg']:+.2f}±{mount['pitch_sd_deg']:.2f}° "
        f"({mount['frames']} frames)"
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="horizon stream", description=__doc__)
    parser.add_argument("source", help="video file, folder of images (sorted), or camera index")
    parser.add_argument("--url", default="ws://127.0.0.1:8000/v1/stream", help="service websocket")
    parser.add_argument("--out", type=Path, metavar="MP4", help="annotated H.264 MP4 to write")
    parser.add_argument(
        "--jsonl", type=Path, metavar="PATH", help="results, one JSON object per frame"
    )
    parser.add_argument(
        "--plot", type=Path, metavar="PNG", help="PNG plot of offset and slope over time"
    )
    parser.add_argument(
        "--summary-json", type=Path, metavar="PATH", help="summary (and metrics) as JSON"
    )
    parser.add_argument(
        "--fps",
        type=float,
        help="send at most N frames/s (simulates a live camera); also the frame rate of folders",
    )
    parser.add_argument(
        "--intrinsics",
        type=parse_intrinsics,
        metavar="FX,FY,CX,CY",
        help="the frames' intrinsics in pixels (default: the labels' K, else the service's)",
    )
    parser.add_argument(
        "--api-key",
        metavar="KEY",
        default=os.environ.get("HORIZON_API_KEY"),
        help="API key (default: $HORIZON_API_KEY)",
    )
    parser.add_argument(
        "--labels",
        type=Path,
        metavar="LABELS.jsonl",
        help="labels.jsonl (the data format): adds metrics",
    )
    parser.add_argument(
        "--window",
        type=int,
        default=2,
        help="most frames unanswered (default 2, the service's default in-flight limit; see "
        "bench/client_window.py)",
    )
    parser.add_argument(
        "--drop-policy",
        choices=("none", "latest"),
        help="service drop policy (default: none for files and folders, latest for cameras)",
    )
    parser.add_argument(
        "--lanes",
        action="store_true",
        help="measure the lane lines' vanishing point in every frame and compare it with the "
        "estimates (road video; needs no labels)",
    )
    parser.add_argument(
        "--smoothing",
        type=float,
        help="alpha (0, 1] of the warm-started exponential smoothing (default: the service's; "
        "1 = off)",
    )
    parser.add_argument(
        "--no-calibration",
        action="store_true",
        help="the service does not learn the camera's mount (no calibrated line)",
    )
    parser.add_argument(
        "--calibration-time-constant",
        type=float,
        metavar="FRAMES",
        help="the mount estimate's memory in frames (default: the service's)",
    )
    parser.add_argument(
        "--no-edges",
        action="store_true",
        help="the mount estimate learns from the network's lines alone, not turned by the frame's "
        "near-vertical edges (saves the service 3-15 ms of decode-pool time per frame)",
    )
    parser.add_argument(
        "--no-motion",
        action="store_true",
        help="the mount estimate's lines are not moved through each frame's focus of expansion "
        "(the direction of travel; saves the service 3-10 ms of CPU per frame)",
    )
    parser.add_argument(
        "--mount",
        type=parse_mount,
        metavar="ROLL,PITCH[,SD]",
        help="a known camera mount in degrees to start the service's estimate from",
    )
    parser.add_argument("--jpeg-quality", type=int, default=90, help="JPEG quality 1-100")
    parser.add_argument("--max-frames", type=int, help="stop after this many frames")
    parser.add_argument("--max-reconnects", type=int, default=5, help="attempts before giving up")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def _limited(frames: Iterator[Frame], limit: int | None) -> Iterator[Frame]:
    return frames if limit is None else itertools.islice(frames, limit)


class _Outputs:
    """Collects results in order; writes the annotated video and drives the progress bar."""

    def __init__(
        self,
        args: argparse.Namespace,
        fps: float,
        total: int | None,
        labels: list[FrameLabel] | None,
    ) -> None:
        from tqdm import tqdm

        self.results: list[FrameResult] = []
        self.labels = labels
        self.lanes: list[LanePoint] | None = [] if args.lanes else None
        self.frame_height: int | None = None
        self.writer = None
        if args.out is not None:
            from clients.annotate import VideoWriter

            self.writer = VideoWriter(args.out, fps)
        self.recent_rtt: deque[float] = deque(maxlen=30)
        self.last_mount: dict[str, Any] | None = None
        self.bar = tqdm(
            total=total,
            unit="frame",
            disable=True if args.quiet else None,
            dynamic_ncols=True,
            file=sys.stderr,
        )

    def __call__(self, frame: Frame, result: FrameResult) -> None:
        self.results.append(result)
        self.frame_height = frame.image.shape[0]
        point = None
        if self.lanes is not None:
            point = lane_vanishing_point(frame.image, frame.index)
            if point is not None:
                self.lanes.append(point)
        if self.writer is not None:
            from clients.annotate import annotate

            truth = None
            if self.labels and frame.index < len(self.labels):
                truth = self.labels[frame.index].horizon
            marker = None if point is None else (point.x, point.y)
            self.writer.write(annotate(frame.image, result, truth, marker))
        if result.rtt_ms is not None and result.ok:
            self.recent_rtt.append(result.rtt_ms)
        if result.ok and "mount" in result.message:
            self.last_mount = result.message
        self.bar.update(1)
        if self.recent_rtt and self.bar.n % 5 == 0:
            ordered = sorted(self.recent_rtt)
            text = f"latency {ordered[len(ordered) // 2]:.0f} ms"
            mount = format_mount(self.last_mount) if self.last_mount else None
            self.bar.set_postfix_str(text + (f", {mount}" if mount else ""), refresh=False)

    def close(self) -> None:
        self.bar.close()
        if self.writer is not None:
            self.writer.close()


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Stream as ``args`` say; returns ``{"summary", "metrics"?}`` (raises on failure)."""
    labels = load_labels(args.labels) if args.labels is not None else None
    source = open_source(args.source, args.fps)
    intrinsics = args.intrinsics
    if intrinsics is None and labels:
        intrinsics = labels[0].intrinsics
    options = SessionOptions(
        url=args.url,
        api_key=args.api_key,
        intrinsics=intrinsics,
        smoothing=args.smoothing,
        calibration=calibration_option(args),
        drop_policy=args.drop_policy or ("latest" if source.live else "none"),
        window=args.window,
        jpeg_quality=args.jpeg_quality,
        fps=args.fps,
        max_reconnects=args.max_reconnects,
    )
    total = source.frame_count
    if args.max_frames is not None:
        total = args.max_frames if total is None else min(total, args.max_frames)
    fps = args.fps or source.fps or DEFAULT_FOLDER_FPS
    outputs = _Outputs(args, fps, total, labels)
    try:
        frames = source.frames()
        if source.live:
            frames = latest_only(frames)  # never send a stale frame from the camera's buffer
        summary = StreamSession(options, outputs).run(_limited(frames, args.max_frames))
    finally:
        outputs.close()
        source.close()
    report: dict[str, Any] = {"summary": summary.to_json()}
    print(summary.format())
    if outputs.last_mount is not None:
        report["mount"] = outputs.last_mount["mount"]
        print(f"mount: {format_mount(outputs.last_mount)}")
    if args.jsonl is not None:
        write_results(args.jsonl, outputs.results)
    if args.plot is not None:
        from clients.plot import plot_trajectory

        title = Path(args.source).name or str(args.source)
        plot_trajectory(
            outputs.results, args.plot, labels, fps=fps, title=title, lane_points=outputs.lanes
        )
    if labels:
        scores = evaluate(outputs.results, labels)
        report["metrics"] = scores
        print(format_scores(scores))
    if outputs.lanes is not None and outputs.frame_height is not None:
        truth = [label.horizon for label in labels] if labels else None
        report["lanes"] = lane_report(outputs.results, outputs.lanes, outputs.frame_height, truth)
        print(format_lane_report(report["lanes"], len(outputs.results)))
    for name in ("out", "jsonl", "plot"):
        path = getattr(args, name)
        if path is not None and (name != "out" or (outputs.writer and outputs.writer.frames)):
            print(f"wrote {path}")
    if args.summary_json is not None:
        args.summary_json.parent.mkdir(parents=True, exist_ok=True)
        args.summary_json.write_text(json.dumps(report, indent=2) + "\n")
    return report


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        run(args)
    except (StreamError, SourceError, DatasetError, GeometryError, ValueError) as exc:
        print(f"horizon stream: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("horizon stream: interrupted", file=sys.stderr)
        return 130
    return 0
