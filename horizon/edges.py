"""The image's own verticals: a roll measurement that needs no training and knows no mount.

World verticals (poles, building edges, door frames) project to lines through the **zenith
vanishing point** ``v = K up`` of the camera's up vector. So a line's roll can be checked against
the image: find line segments (OpenCV's LSD), keep those within ``window_deg`` of the line from
their midpoint to the zenith, and take the length-weighted median of their signed deviation. A
median of 0 means the edges agree with the line's roll; otherwise :func:`refine` turns the line
about the optical axis (the principal point) by that median, a few times, until they agree. The
line's pitch (its offset through the principal point) is kept. With fewer than ``min_segments``
segments in the window (open road, sky, a black frame) the line is left as it is.

On KITTI the edges agree with the OXTS labels' roll to 0.0-0.2 degrees per recording date
(docs/results/folds/verticals.py), while the fold networks misread the 2011_09_30 rig by about
1.7 degrees. The service feeds the turned line, not the network's, to the mount estimator
(:mod:`horizon.calibration`) when a stream's ``calibration.edges`` is on.

Numpy and OpenCV only; pure functions (the service calls them on its decode pool).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from horizon.geometry import (
    FloatArray,
    Horizon,
    Intrinsics,
    Pose,
    horizon_from_up,
    up_from_horizon,
)

WINDOW_DEG = 6.0
"""Segments farther than this from the line to the zenith are not verticals of this line's camera
(docs/results/folds/verticals.py; 6 was the first value tried, nothing was tuned)."""
MIN_LENGTH = 15.0
"""Shortest segment kept, in pixels of the image the detector ran on."""
MIN_SEGMENTS = 5
"""Fewer segments in the window than this leave a line as it is."""
LSD_SCALE = 0.5
"""LSD's own Gaussian down-sampling of the image it is given. Chosen from OpenCV's default 0.8
and 0.5 on the four validation video sets through the service's path (calibrated + edges AUC,
0.8 / 0.5: 0013 85.64 / 83.84, 04 85.82 / 86.16, 0013 x8 77.20 / 77.14, 04 x12 72.74 / 73.54): the
better worst set, a mean 0.2 lower, and a third of the detector's time (16 / 6 ms at 625x190)."""
DETECT_WIDTH = 640
"""Wider frames are reduced (area average) to this width before the detector runs: LSD's cost grows
with the pixels, and a 640-pixel frame keeps the long edges that carry the roll."""


@dataclass(frozen=True)
class Segments:
    """Line segments of one image: ``(N, 2)`` endpoints ``a`` and ``b``, in that image's pixels."""

    a: FloatArray
    b: FloatArray

    def __post_init__(self) -> None:
        if self.a.shape != self.b.shape or self.a.ndim != 2 or self.a.shape[1] != 2:
            raise ValueError(
                f"segment ends must be two (N, 2) arrays, got {self.a.shape} and {self.b.shape}"
            )

    def __len__(self) -> int:
        return int(self.a.shape[0])

    @property
    def lengths(self) -> FloatArray:
        return np.asarray(np.hypot(*(self.b - self.a).T), dtype=np.float64)

    @classmethod
    def empty(cls) -> Segments:
        return cls(np.zeros((0, 2)), np.zeros((0, 2)))


@dataclass(frozen=True)
class EdgeTurn:
    """What :func:`refine` did: the turned line, how much it changed the camera's roll (degrees,
    :class:`horizon.geometry.Pose` signs) and the segments it rests on (0: too few; the line is
    unchanged)."""

    horizon: Horizon
    turn_deg: float
    segments: int


def find_segments(
    image: npt.NDArray[np.uint8],
    min_length: float = MIN_LENGTH,
    detect_width: int = DETECT_WIDTH,
    lsd_scale: float | None = None,
    bgr: bool = False,
) -> Segments:
    """LSD segments of a grey ``(H, W)`` or colour ``(H, W, 3)`` image (RGB, or BGR with ``bgr``:
    OpenCV's decoders' order), in the image's pixels; detected at most ``detect_width`` wide, and those
    shorter than ``min_length`` pixels *there* dropped; ``lsd_scale``: LSD's own down-sampling
    (None: :data:`LSD_SCALE`)."""
    if image.ndim == 3:
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if bgr else cv2.COLOR_RGB2GRAY)
    elif image.ndim == 2:
        grey = image
    else:
        raise ValueError(f"expected an (H, W) or (H, W, 3) image, got shape {image.shape}")
    scale = 1.0
    if grey.shape[1] > detect_width:
        scale = detect_width / grey.shape[1]
        size = (detect_width, max(1, round(grey.shape[0] * scale)))
        grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
    detector = cv2.createLineSegmentDetector(
        cv2.LSD_REFINE_STD, LSD_SCALE if lsd_scale is None else lsd_scale
    )
    found = detector.detect(np.ascontiguousarray(grey))[0]
    if found is None:
        return Segments.empty()
    ends = found.reshape(-1, 4).astype(np.float64)
    keep = np.hypot(ends[:, 2] - ends[:, 0], ends[:, 3] - ends[:, 1]) >= min_length
    # pixel centres: x_full + 0.5 = (x_small + 0.5) / scale
    ends = (ends[keep] + 0.5) / scale - 0.5
    return Segments(ends[:, :2], ends[:, 2:])


def deviations(segments: Segments, up: npt.ArrayLike, k: npt.ArrayLike) -> FloatArray:
    """Signed angle (radians, in [-pi/2, pi/2)) from the line joining each segment's midpoint and
    the vanishing point ``K up`` to the segment; positive where the segment leans more like a
    backslash (lower end to the right) than that line."""
    v = np.asarray(k, dtype=np.float64) @ np.asarray(up, dtype=np.float64)
    mid = 0.5 * (segments.a + segments.b)
    towards = v[:2][None, :] - mid * v[2]
    d = segments.b - segments.a
    # each direction's angle from the image's vertical, folded so a segment's two ends agree
    angle = np.arctan2(d[:, 0], d[:, 1]) - np.arctan2(towards[:, 0], towards[:, 1])
    return np.asarray((angle + math.pi / 2) % math.pi - math.pi / 2, dtype=np.float64)


def weighted_median(values: FloatArray, weights: FloatArray) -> float:
    """The value below which half the total weight lies (the lower one at an exact tie)."""
    if len(values) == 0:
        raise ValueError("no values")
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, 0.5 * cumulative[-1])])


def residual_roll(
    segments: Segments,
    up: npt.ArrayLike,
    k: npt.ArrayLike,
    window_deg: float = WINDOW_DEG,
    min_segments: int = MIN_SEGMENTS,
) -> tuple[float, int] | None:
    """Length-weighted median deviation (degrees) of the segments within ``window_deg`` of the
    zenith of ``up`` and how many they are, or None when fewer than ``min_segments``."""
    if len(segments) < min_segments:
        return None
    dev = deviations(segments, up, k)
    keep = np.abs(dev) < math.radians(window_deg)
    if int(keep.sum()) < min_segments:
        return None
    return math.degrees(weighted_median(dev[keep], segments.lengths[keep])), int(keep.sum())


def _turned(up: FloatArray, angle_rad: float) -> FloatArray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ up


def refine(
    horizon: Horizon,
    intrinsics: Intrinsics,
    segments: Segments,
    window_deg: float = WINDOW_DEG,
    min_segments: int = MIN_SEGMENTS,
    iterations: int = 3,
) -> EdgeTurn:
    """``horizon`` turned about the optical axis until the image's near-verticals agree with its
    zenith (see the module's docstring); unchanged with fewer than ``min_segments`` of them."""
    start = up = up_from_horizon(horizon, intrinsics)
    k = intrinsics.matrix()
    used = 0
    for _ in range(iterations):
        found = residual_roll(segments, up, k, window_deg, min_segments)
        if found is None:
            break
        # turning up by +a about the optical axis turns its zenith's direction by -a
        up = _turned(up, -math.radians(found[0]))
        used = found[1]
    if used == 0:
        return EdgeTurn(horizon, 0.0, 0)
    turn = Pose.from_up(up).roll_deg - Pose.from_up(start).roll_deg
    turned = horizon_from_up(up, intrinsics, horizon.width, horizon.height)
    return EdgeTurn(turned, (turn + 180.0) % 360.0 - 180.0, used)
