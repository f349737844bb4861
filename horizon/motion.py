"""The camera's direction of travel from two consecutive frames: a pitch cue needing no training.

A car drives along its road, and its road is level on average, so the direction of travel is
horizontal on average and its vanishing point (the **focus of expansion**, the epipole of two
consecutive frames) lies on the horizon. The epipole comes from the fundamental matrix of points
tracked between the frames, so it needs neither the intrinsics nor a rotation-free motion: a
turning or pitching car moves the epipole exactly as it moves the horizon. What it cannot see is
the road's grade (a 2 % grade puts the epipole about 1.1 deg above the horizon); the service's
mount estimator averages it over a drive.

On KITTI (the labelled drives 0009, 0013, odometry 04 and 06, 625x190 frames tracked at 320x97)
epipoles were found on 98-99 % of the frames, a median -0.07 to +0.51 % of the image height from
the labelled horizon (per-frame median absolute deviation 1.1-1.7 %). On the report-only drive
0005 (frames 0-49, the bumpiest, possibly on a grade) on 43 of 49, a median +2.1 % below it.

The steps (:func:`epipole`): corners (Shi-Tomasi) in the earlier frame, tracked into the later
one by pyramidal Lucas-Kanade and back (a track must return within ``back_px``), a fundamental
matrix by RANSAC refitted (8-point, least squares) to the tracks that agree with it, and its left
null vector: the epipole in the later frame. No epipole when the frames barely moved (median
track under ``min_flow_px``), when one homography carries most tracks (a rotation only, or a flat
scene: no parallax to read the travel from), or when it lies far outside the frame (sideways
motion). Frames are tracked at most :data:`WIDTH` pixels wide (:func:`reduce`), so a frame costs
the same whatever the camera. :func:`through` moves a line to pass through the point.

Numpy and OpenCV only; the service imports it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from horizon.geometry import Horizon

GreyImage = npt.NDArray[np.uint8]

# frames are tracked at most this wide (a fixed cost per frame whatever the camera's size)
WIDTH = 320
MAX_CORNERS = 200
MIN_TRACKS = 20
WINDOW_PX = 9
LEVELS = 2
BACK_PX = 0.7
MIN_FLOW_PX = 0.25
RANSAC_PX = 0.5
# a homography carrying this share of the tracks within HOMOGRAPHY_PX: no parallax
HOMOGRAPHY_SHARE = 0.8
HOMOGRAPHY_PX = 1.0
HOMOGRAPHY_TRIES = 100
# how far outside the frame an epipole may lie, as a fraction of its width and height
MARGIN = 0.5


def reduce(grey: GreyImage, width: int = WIDTH) -> GreyImage:
    """``grey`` shrunk (area average) to at most ``width`` pixels wide, its aspect kept."""
    if grey.ndim != 2:
        raise ValueError(f"a grey frame (height, width), got shape {grey.shape}")
    if grey.shape[1] <= width:
        return grey
    height = max(1, round(grey.shape[0] * width / grey.shape[1]))
    return np.asarray(cv2.resize(grey, (width, height), interpolation=cv2.INTER_AREA), np.uint8)


@dataclass(frozen=True)
class Epipole:
    """The focus of expansion in the later frame's pixels and the tracks that agreed on it."""

    x: float
    y: float
    inliers: int
    tracks: int

    def scaled(self, factor_x: float, factor_y: float) -> Epipole:
        """The same point in an image ``factor`` times the size (pixel centres kept)."""
        x = (self.x + 0.5) * factor_x - 0.5
        y = (self.y + 0.5) * factor_y - 0.5
        return Epipole(x, y, self.inliers, self.tracks)


def track(
    earlier: GreyImage,
    later: GreyImage,
    max_corners: int = MAX_CORNERS,
    back_px: float = BACK_PX,
    window_px: int = WINDOW_PX,
    levels: int = LEVELS,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Corners of ``earlier`` and where they are in ``later`` (two ``(n, 2)`` arrays), only the
    tracks that Lucas-Kanade finds both ways and that return within ``back_px``."""
    if earlier.shape != later.shape or earlier.ndim != 2:
        raise ValueError(f"two grey frames of one size, got {earlier.shape} and {later.shape}")
    empty = np.zeros((0, 2), dtype=np.float64)
    corners = cv2.goodFeaturesToTrack(earlier, max_corners, 0.01, 7, blockSize=7)
    if corners is None:
        return empty, empty
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
    window = (window_px, window_px)
    ahead, found, _ = cv2.calcOpticalFlowPyrLK(
        earlier, later, corners, None, winSize=window, maxLevel=levels, criteria=criteria
    )
    back, found_back, _ = cv2.calcOpticalFlowPyrLK(
        later, earlier, ahead, None, winSize=window, maxLevel=levels, criteria=criteria
    )
    returned = np.linalg.norm((back - corners)[:, 0], axis=1) < back_px
    keep = (found[:, 0] == 1) & (found_back[:, 0] == 1) & returned
    return (
        corners[keep, 0].astype(np.float64),
        ahead[keep, 0].astype(np.float64),
    )


def epipole(
    earlier: GreyImage,
    later: GreyImage,
    min_tracks: int = MIN_TRACKS,
    min_flow_px: float = MIN_FLOW_PX,
    ransac_px: float = RANSAC_PX,
) -> Epipole | None:
    """The focus of expansion of the motion from ``earlier`` to ``later`` (grey frames of one
    size), in ``later``'s pixels, or None where the frames cannot show it (module docstring; an
    OpenCV failure on unusual tracks is one such case).

    Raises:
        ValueError: frames that are not grey or not of one size.
    """
    try:
        return _epipole(earlier, later, min_tracks, min_flow_px, ransac_px)
    except cv2.error:  # an estimator's assertion on degenerate tracks
        return None


def _epipole(
    earlier: GreyImage, later: GreyImage, min_tracks: int, min_flow_px: float, ransac_px: float
) -> Epipole | None:
    a, b = track(earlier, later)
    if len(a) < min_tracks or float(np.median(np.linalg.norm(b - a, axis=1))) < min_flow_px:
        return None
    # a fixed seed: the same frames give the same epipole on every run
    cv2.setRNGSeed(0)
    fundamental, inlying = cv2.findFundamentalMat(a, b, cv2.FM_RANSAC, ransac_px, 0.999)
    if fundamental is None or fundamental.shape != (3, 3):
        return None
    agree = inlying[:, 0] == 1
    inliers = int(agree.sum())
    if inliers < min_tracks:
        return None
    # RANSAC's model rests on 7 tracks; the least-squares fit to all that agree is steadier
    fundamental, _ = cv2.findFundamentalMat(a[agree], b[agree], cv2.FM_8POINT)
    if fundamental is None or fundamental.shape != (3, 3):
        return None
    # parallax: where one homography carries most tracks (a rotation only, or a flat scene), the
    # fundamental matrix is not determined; RANSAC stops early when it finds one, so few tries do
    _, planar = cv2.findHomography(a, b, cv2.RANSAC, HOMOGRAPHY_PX, maxIters=HOMOGRAPHY_TRIES)
    if planar is not None and int(planar.sum()) >= HOMOGRAPHY_SHARE * len(a):
        return None
    # x_later^T F x_earlier = 0: the later frame's epipole is F's left null vector
    u, _, _ = np.linalg.svd(fundamental)
    e = u[:, 2]
    height, width = later.shape
    if abs(e[2]) < 1e-12:
        return None
    x, y = float(e[0] / e[2]), float(e[1] / e[2])
    if not (-MARGIN * width <= x <= (1 + MARGIN) * width):
        return None
    if not (-MARGIN * height <= y <= (1 + MARGIN) * height):
        return None
    return Epipole(x, y, inliers, len(a))


def through(horizon: Horizon, x: float, y: float) -> Horizon:
    """``horizon`` moved up or down, its slope kept, to pass through the point ``(x, y)``."""
    slope = (horizon.y_right - horizon.y_left) / horizon.width
    y_left = y - x * slope
    return Horizon(horizon.width, horizon.height, y_left, y_left + slope * horizon.width)
