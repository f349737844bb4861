"""Draw the service's answers on frames and write them as an H.264 MP4 that browsers play.

The raw estimate is a thin line, the smoothed one a thick line, the calibrated one (when the stream
has calibration on) a wider dashed pink line under the smoothed one, so that where the two agree its
dashes edge it (as the live page draws them, in its colours), the ground truth (when known) a thin
dashed white line, the lane lines' vanishing point (when measured, :mod:`clients.lanes`) a cyan
ring; a readout gives roll, pitch, the learnt mount and latency, and a legend at the bottom-left
names the lines drawn (``raw``, ``smoothed``, ``calibrated``, ``truth``, as
:mod:`clients.plot` labels them). Lines are drawn in the image coordinates
of :mod:`horizon.geometry` (OpenCV's pixel centres are at integer + 0.5 there, hence the sub-pixel
shift). Video is written with PyAV's libx264 in ``yuv420p`` (OpenCV's ``mp4v`` does not play in
Chromium); odd frame sizes are padded by one replicated row or column, since H.264 in 4:2:0 needs
even sizes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from clients.evaluation import calibrated
from clients.results import FrameResult
from horizon.geometry import Horizon

UInt8Image = npt.NDArray[np.uint8]

Colour = tuple[int, int, int]

RAW_COLOUR: Colour = (0, 215, 255)  # BGR amber
SMOOTHED_COLOUR: Colour = (80, 255, 0)  # BGR green
CALIBRATED_COLOUR: Colour = (210, 77, 255)  # BGR #ff4dd2, the live page's calibrated pink
TRUTH_COLOUR: Colour = (255, 255, 255)
LANE_POINT_COLOUR: Colour = (255, 255, 0)  # BGR cyan, apart from the calibrated pink
_SHIFT = 4  # fixed-point bits for sub-pixel line drawing


@dataclass(frozen=True)
class LegendEntry:
    """One line of the legend: its name, colour and whether it is dashed."""

    name: str
    colour: Colour
    dashed: bool = False


def _scale(image: UInt8Image) -> float:
    """Drawing scale: 1 for a 360-pixel-high frame (line widths and text grow with the frame)."""
    return max(0.35, float(min(image.shape[0], image.shape[1])) / 360.0)


def draw_line(
    image: UInt8Image,
    horizon: Horizon,
    colour: tuple[int, int, int],
    thickness: int,
    dashed: bool = False,
) -> None:
    """Draw ``horizon`` across ``image`` in place (it is resized to the image if need be)."""
    height, width = image.shape[:2]
    if (horizon.width, horizon.height) != (width, height):
        horizon = horizon.resize(width, height)
    one = 1 << _SHIFT

    def point(x: float, y: float) -> tuple[int, int]:
        # Corner coordinates to OpenCV's pixel-centre coordinates, in fixed point, clamped so that
        # wild estimates still draw.
        y = float(np.clip(y, -4 * height, 5 * height))
        return int(round((x - 0.5) * one)), int(round((y - 0.5) * one))

    if not dashed:
        cv2.line(
            image,
            point(0.0, horizon.y_left),
            point(width, horizon.y_right),
            colour,
            thickness,
            cv2.LINE_AA,
            _SHIFT,
        )
        return
    dash = max(8.0, width / 40.0)
    x = 0.0
    while x < width:
        x_end = min(width, x + dash)
        y0, y1 = horizon.y_at([x, x_end])
        cv2.line(image, point(x, y0), point(x_end, y1), colour, thickness, cv2.LINE_AA, _SHIFT)
        x += 2 * dash


def draw_readout(image: UInt8Image, lines: list[str]) -> None:
    """Text lines in a dark box at the top-left corner, in place."""
    scale = 0.45 * _scale(image)
    thickness = max(1, int(round(_scale(image))))
    pad = max(2, int(round(6 * _scale(image))))
    sizes = [cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)[0] for text in lines]
    line_height = max(h for _, h in sizes) + pad
    box_w = max(w for w, _ in sizes) + 2 * pad
    box_h = line_height * len(lines) + pad
    overlay = image[:box_h, :box_w].copy()
    image[:box_h, :box_w] = (overlay * 0.35).astype(np.uint8)
    for index, text in enumerate(lines):
        y = line_height * (index + 1)
        cv2.putText(
            image,
            text,
            (pad, y),
            cv2.FONT_HERSHEY_SIMPLEX,
            scale,
            (255, 255, 255),
            thickness,
            cv2.LINE_AA,
        )


def draw_legend(image: UInt8Image, entries: list[LegendEntry]) -> None:
    """A swatch (solid or dashed) and a name per entry in a dark box at the bottom-left, in place."""
    if not entries:
        return
    s = _scale(image)
    scale = 0.4 * s
    thickness = max(1, int(round(s)))
    pad = max(2, int(round(5 * s)))
    swatch = max(12, int(round(30 * s)))
    sizes = [
        cv2.getTextSize(e.name, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)[0] for e in entries
    ]
    line_height = max(h for _, h in sizes) + pad
    height, width = image.shape[:2]
    box_w = min(width, swatch + max(w for w, _ in sizes) + 3 * pad)
    top = max(0, height - line_height * len(entries) - pad)
    image[top:, :box_w] = (image[top:, :box_w] * 0.35).astype(np.uint8)
    dash = max(3, swatch // 5)
    for index, entry in enumerate(entries):
        baseline = top + line_height * (index + 1)
        y = baseline - (line_height - pad) // 2
        rows = slice(max(0, y - thickness), y + thickness)
        step = 2 * dash if entry.dashed else swatch
        for x in range(pad, pad + swatch, step):
            image[rows, x : min(pad + swatch, x + (dash if entry.dashed else swatch))] = (
                entry.colour
            )
        cv2.putText(
            image,
            entry.name,
            (2 * pad + swatch, baseline),
            cv2.FONT_HERSHEY_SIMPLEX,
            scale,
            (255, 255, 255),
            thickness,
            cv2.LINE_AA,
        )


def draw_point(image: UInt8Image, x: float, y: float, colour: tuple[int, int, int]) -> None:
    """A ring around the point ``(x, y)`` (image coordinates), in place; off-image points are skipped."""
    height, width = image.shape[:2]
    if not (0 <= x <= width and 0 <= y <= height):
        return
    s = _scale(image)
    one = 1 << _SHIFT
    centre = (int(round((x - 0.5) * one)), int(round((y - 0.5) * one)))
    radius = int(round(max(3.0, 6.0 * s) * one))
    cv2.circle(image, centre, radius, colour, max(1, int(round(s))), cv2.LINE_AA, _SHIFT)


def annotate(
    image: UInt8Image,
    result: FrameResult | None,
    truth: Horizon | None = None,
    lane_point: tuple[float, float] | None = None,
) -> UInt8Image:
    """A copy of the BGR ``image`` with the result (and the truth, the lane point) drawn on it.

    The calibrated line is drawn when the answer carries one (the stream has calibration on), the
    mount in the readout when it carries ``mount``; the legend names the lines drawn.
    """
    out = np.array(image, dtype=np.uint8, copy=True)
    s = _scale(out)
    legend: list[LegendEntry] = []
    if truth is not None:
        draw_line(out, truth, TRUTH_COLOUR, max(1, int(round(s))), dashed=True)
    if lane_point is not None:
        draw_point(out, lane_point[0], lane_point[1], LANE_POINT_COLOUR)
    if result is None or not result.ok:
        status = "no result" if result is None else result.status
        draw_readout(out, [f"frame {'' if result is None else result.source_frame}: {status}"])
        if truth is not None:
            draw_legend(out, [LegendEntry("truth", TRUTH_COLOUR, dashed=True)])
        return out
    calibrated_line = calibrated(result)
    if calibrated_line is not None:
        # Under the smoothed line and wider, as on the live page: where they agree, dashes edge it.
        draw_line(out, calibrated_line, CALIBRATED_COLOUR, max(5, int(round(7 * s))), dashed=True)
    draw_line(out, result.smoothed, SMOOTHED_COLOUR, max(3, int(round(4 * s))))
    draw_line(out, result.raw, RAW_COLOUR, max(1, int(round(s))))
    legend += [LegendEntry("raw", RAW_COLOUR), LegendEntry("smoothed", SMOOTHED_COLOUR)]
    if calibrated_line is not None:
        legend.append(LegendEntry("calibrated", CALIBRATED_COLOUR, dashed=True))
    if truth is not None:
        legend.append(LegendEntry("truth", TRUTH_COLOUR, dashed=True))
    latency = result.rtt_ms if result.rtt_ms is not None else result.server_latency_ms
    lines = [
        f"roll {result.roll_deg:+.2f} deg  pitch {result.pitch_deg:+.2f} deg",
        f"frame {result.message.get('frame', result.seq)}"
        + ("" if latency is None else f"  latency {latency:.0f} ms"),
    ]
    mount = result.message.get("mount")
    if mount:
        lines.append(
            f"mount {mount['status']}: roll {mount['roll_deg']:+.2f} "
            f"pitch {mount['pitch_deg']:+.2f} deg"
        )
    draw_readout(out, lines)
    draw_legend(out, legend)
    return out


class VideoWriter:
    """Write BGR frames to an H.264 MP4 (PyAV, libx264, yuv420p); opened at the first frame.

    Args:
        path: output file (its folder is created).
        fps: frame rate of the video.
        crf: x264 constant rate factor (lower is better quality, 23 is x264's default).
    """

    def __init__(self, path: str | os.PathLike[str], fps: float, crf: int = 23) -> None:
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.path = Path(path)
        self.fps = fps
        self.crf = crf
        self.frames = 0
        self._container: Any = None
        self._stream: Any = None
        self._size: tuple[int, int] | None = None

    def _open(self, width: int, height: int) -> None:
        import av

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(self.path), mode="w")
        rate = Fraction(self.fps).limit_denominator(1001)
        self._stream = self._container.add_stream("libx264", rate=rate)
        self._stream.width = width + width % 2
        self._stream.height = height + height % 2
        self._stream.pix_fmt = "yuv420p"
        self._stream.options = {"crf": str(self.crf), "preset": "veryfast"}
        self._size = (width, height)

    def write(self, image: UInt8Image) -> None:
        """Append one BGR frame; every frame must have the first frame's size."""
        import av

        height, width = image.shape[:2]
        if self._container is None:
            self._open(width, height)
        if self._size != (width, height):
            video_w, video_h = self._size or (0, 0)
            raise ValueError(
                f"{self.path}: frame {self.frames} is {width}x{height}, "
                f"the video is {video_w}x{video_h}"
            )
        if width % 2 or height % 2:
            image = np.asarray(
                cv2.copyMakeBorder(image, 0, height % 2, 0, width % 2, cv2.BORDER_REPLICATE),
                dtype=np.uint8,
            )
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="bgr24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and close the file (a writer that got no frame writes nothing)."""
        if self._container is None:
            return
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        self._container = None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
