"""The lane lines' vanishing point: a label-free check of a horizon estimate on road video.

Painted lane lines are parallel lines on the road; in the image they meet at the vanishing point of
the road's direction. When the road ahead is level (no grade relative to gravity) that point lies
on the horizon; on a slope it lies ``f * tan(grade)`` pixels above (uphill) or below (downhill) it,
about 15 px per degree at 960x540 with a 60-degree field of view. So the vertical distance between
the lane vanishing point and an estimated horizon is not an error against truth: it mixes the
estimate's error with the road's grade (and the camera's own pitch vibration, which moves both
together). Its spread over a clip and its bias are still telling, and they need no labels.

The point is found per frame without a model: Canny edges in a trapezoid over the road (the lower
40 % of the frame, narrowing upwards), probabilistic Hough segments, only those steeper than 20 and
flatter than 75 degrees (lane lines in perspective; not car bottoms or poles), then the point
nearest to all segment lines in the least-squares sense, re-fitted twice on the segments within
``max(3 px, 1 % of the width)`` of it. A frame gets no point unless segments leaning left and
segments leaning right both survive with at least ``MIN_SIDE_LENGTH`` of the height in total each,
and the point lies across the image and above the trapezoid (where lines on the road in front must
meet): one lane line alone, kerbs and shadows of a street without markings give nothing. A clip's
distances are reported only when at least ``MIN_FRAMES_FRACTION`` of its frames have a point.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from clients.results import FrameResult
from horizon.geometry import Horizon

UInt8Image = npt.NDArray[np.uint8]

ROI_TOP = 0.6  # the trapezoid's top edge, as a fraction of the height from the top
MIN_ANGLE_DEG, MAX_ANGLE_DEG = 20.0, 75.0  # segment angle from the horizontal
MIN_SIDE_LENGTH = 0.1  # agreeing segments' total length on each side, as a fraction of the height
MIN_FRAMES_FRACTION = 0.25


@dataclass(frozen=True)
class LanePoint:
    """The lane lines' vanishing point in one frame (image coordinates of :mod:`horizon.geometry`).

    Attributes:
        frame: the frame's index in its source.
        x, y: the point in pixels.
        segments: Hough segments that agree on it (both sides together).
    """

    frame: int
    x: float
    y: float
    segments: int


def _segments(image: UInt8Image) -> npt.NDArray[np.float64] | None:
    height, width = image.shape[:2]
    gray = cv2.GaussianBlur(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), (5, 5), 0)
    edges = cv2.Canny(gray, 50, 150)
    corners = [(0.05, 1.0), (0.45, ROI_TOP), (0.55, ROI_TOP), (0.95, 1.0)]
    trapezoid = np.array([(fx * width, fy * height) for fx, fy in corners], dtype=np.int32)
    mask = np.zeros_like(edges)
    cv2.fillPoly(mask, [trapezoid], 255)
    found = cv2.HoughLinesP(
        cv2.bitwise_and(edges, mask),
        1,
        math.pi / 180,
        20,
        minLineLength=max(10, width // 48),
        maxLineGap=10,
    )
    return None if found is None else np.asarray(found, dtype=np.float64).reshape(-1, 4)


def lane_vanishing_point(image: UInt8Image, frame: int = 0) -> LanePoint | None:
    """The lane lines' vanishing point of one BGR ``uint8`` frame, or None when not measurable."""
    segments = _segments(image)
    if segments is None:
        return None
    width = image.shape[1]
    dx = segments[:, 2] - segments[:, 0]
    dy = segments[:, 3] - segments[:, 1]
    length = np.hypot(dx, dy)
    angle = np.degrees(np.arctan2(np.abs(dy), np.abs(dx)))
    steep = (angle > MIN_ANGLE_DEG) & (angle < MAX_ANGLE_DEG)
    if not steep.any():
        return None
    segments, dx, dy, length = segments[steep], dx[steep], dy[steep], length[steep]
    leans_right = dx * dy > 0  # in y-down coordinates: the right-hand lane line
    # Each segment's line as n . p = c with a unit normal n.
    normal = np.stack([-dy, dx], axis=1) / length[:, None]
    offset = np.sum(normal * segments[:, :2], axis=1)
    inliers = np.ones(len(length), dtype=bool)
    tolerance = 0.05 * width  # the first fit only drops the wildest segments
    point = np.zeros(2)
    for _ in range(3):
        if not (inliers & leans_right).any() or not (inliers & ~leans_right).any():
            return None
        weight = np.sqrt(length * inliers)
        point, *_ = np.linalg.lstsq(normal * weight[:, None], offset * weight, rcond=None)
        inliers = np.abs(normal @ point - offset) < tolerance
        tolerance = max(3.0, 0.01 * width)
    height = image.shape[0]
    enough = MIN_SIDE_LENGTH * height
    if np.sum(length[inliers & leans_right]) < enough:
        return None
    if np.sum(length[inliers & ~leans_right]) < enough:
        return None
    x, y = float(point[0]), float(point[1])
    if not (0.0 <= x <= width and y < ROI_TOP * height):
        return None
    return LanePoint(frame, x, y, int(inliers.sum()))


def lane_points(frames: Iterable[tuple[int, UInt8Image]]) -> list[LanePoint]:
    """The vanishing point of every ``(index, image)`` frame where one is found."""
    found = (lane_vanishing_point(image, index) for index, image in frames)
    return [point for point in found if point is not None]


def vanishing_point_distances(
    results: Sequence[FrameResult], points: Sequence[LanePoint], name: str = "smoothed"
) -> npt.NDArray[np.float64]:
    """Signed vertical distance from each lane vanishing point to the estimate, over the height.

    Positive when the point lies below the line. Frames with a point but no answer are left out.
    """
    by_frame = {r.source_frame: r for r in results if r.ok}
    distances = []
    for point in points:
        result = by_frame.get(point.frame)
        if result is None:
            continue
        line: Horizon = getattr(result, name)
        distances.append((point.y - float(line.y_at(point.x))) / line.height)
    return np.asarray(distances, dtype=np.float64)


def _distance_stats(distances: npt.NDArray[np.float64], height: float) -> dict[str, float]:
    if distances.size == 0:
        return {}
    magnitude = np.abs(distances)
    return {
        "median": float(np.median(distances)),
        "median_abs": float(np.median(magnitude)),
        "p90_abs": float(np.percentile(magnitude, 90)),
        "median_abs_px": float(np.median(magnitude) * height),
    }


def lane_report(
    results: Sequence[FrameResult],
    points: Sequence[LanePoint],
    height: float,
    truth: Sequence[Horizon] | None = None,
) -> dict[str, Any]:
    """What the lane vanishing points say about a stream's estimates (no labels needed).

    Args:
        results: the stream's results; points: the lane points of its frames.
        height: the frames' height in pixels (the points' image).
        truth: ground-truth lines per source frame, if known (resized to the frames' height and
            aspect when they are for another size).

    Returns:
        ``{"frames_with_point", "point_a_tv", "raw", "smoothed", "truth"?}``: ``point_a_tv`` is the
        mean ``|d y/dt| / H`` of the points themselves (how much the measurement jitters);
        ``raw``/``smoothed`` (and ``truth`` when given, per source frame) hold the signed median
        distance from point to line (a bias: grade or estimate), the median and 90th percentile of
        its magnitude (fractions of the height) and the median magnitude in pixels.
    """
    frames = sum(1 for r in results if r.ok)
    out: dict[str, Any] = {"frames_with_point": len(points)}
    if len(points) < max(2, MIN_FRAMES_FRACTION * frames):
        out["note"] = "too few frames with a lane point to report distances"
        return out
    if len(points) >= 2:
        ys = np.array([p.y for p in points]) / height
        out["point_a_tv"] = float(np.mean(np.abs(np.gradient(ys))))
    for name in ("raw", "smoothed"):
        out[name] = _distance_stats(vanishing_point_distances(results, points, name), height)
    if truth is not None:
        distances = []
        for p in points:
            if 0 <= p.frame < len(truth):
                line = truth[p.frame]
                if line.height != height:
                    line = line.resize(line.width * height / line.height, height)
                distances.append((p.y - float(line.y_at(p.x))) / line.height)
        out["truth"] = _distance_stats(np.asarray(distances, dtype=np.float64), height)
    return out


def format_lane_report(report: dict[str, Any], frames: int) -> str:
    """Human-readable lines of :func:`lane_report`'s output (``frames``: how many were measured)."""
    lines = [f"lane vanishing point found in {report['frames_with_point']} of {frames} frames"]
    if "note" in report:
        lines.append(f"  ({report['note']})")
    for name in ("raw", "smoothed", "truth"):
        stats = report.get(name)
        if stats:
            lines.append(
                f"  point - {name:8s} line: median {stats['median']:+.4f}, median |.| "
                f"{stats['median_abs']:.4f} ({stats['median_abs_px']:.1f} px), "
                f"p90 |.| {stats['p90_abs']:.4f} of the height"
            )
    return "\n".join(lines)
