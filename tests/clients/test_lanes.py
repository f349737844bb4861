"""The lane lines' vanishing point and the label-free steadiness figures (no model, no service)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from clients.demo import DASHCAM_ASSET
from clients.evaluation import estimate_a_tv, truth_a_tv
from clients.lanes import lane_report, lane_vanishing_point, vanishing_point_distances
from clients.results import FrameResult
from clients.sources import open_source
from horizon.geometry import Horizon

WIDTH, HEIGHT = 640, 360


def road_image(vp: tuple[float, float], sides: tuple[bool, bool] = (True, True)) -> np.ndarray:
    """Grey road, dark sky, and two white lane lines from the bottom towards ``vp``."""
    image = np.full((HEIGHT, WIDTH, 3), 60, dtype=np.uint8)
    image[: int(vp[1])] = (120, 80, 40)
    for draw, x_bottom in zip(sides, (0.15 * WIDTH, 0.85 * WIDTH), strict=True):
        if not draw:
            continue
        # Stop the paint 30 % of the way up to the point, as lane markings fade into the distance.
        top = (x_bottom + 0.7 * (vp[0] - x_bottom), HEIGHT + 0.7 * (vp[1] - HEIGHT))
        cv2.line(image, (int(x_bottom), HEIGHT), (int(top[0]), int(top[1])), (255, 255, 255), 5)
    return image


def result(frame: int, y_left: float, y_right: float) -> FrameResult:
    line = {"left": [0, y_left], "right": [WIDTH, y_right]}
    message = {"type": "horizon", "image_size": [WIDTH, HEIGHT], "horizon": line}
    message |= {"smoothed": line, "pose": {"roll_deg": 0.0, "pitch_deg": 0.0}}
    return FrameResult(seq=frame, source_frame=frame, status="ok", message=message)


@pytest.mark.parametrize("vp", [(320.0, 180.0), (290.0, 200.0), (360.0, 165.0)])
def test_two_lane_lines_meet_at_the_point(vp: tuple[float, float]) -> None:
    point = lane_vanishing_point(road_image(vp), frame=7)
    assert point is not None and point.frame == 7
    assert abs(point.x - vp[0]) < 4.0 and abs(point.y - vp[1]) < 4.0


def test_no_point_without_both_sides() -> None:
    assert lane_vanishing_point(road_image((320.0, 180.0), sides=(True, False))) is None
    assert lane_vanishing_point(road_image((320.0, 180.0), sides=(False, False))) is None
    assert lane_vanishing_point(np.zeros((HEIGHT, WIDTH, 3), np.uint8)) is None


def test_the_committed_clip_has_a_point_in_every_frame() -> None:
    source = open_source(str(DASHCAM_ASSET))
    try:
        frames = [frame for _, frame in zip(range(25), source.frames(), strict=False)]
    finally:
        source.close()
    points = [lane_vanishing_point(f.image, f.index) for f in frames]
    assert all(p is not None for p in points)
    ys = np.array([p.y for p in points if p is not None])
    xs = np.array([p.x for p in points if p is not None])
    # The road's vanishing point of this clip: near the centre column, a little below mid-height,
    # moving by a few pixels from frame to frame.
    assert np.all(np.abs(xs - 480) < 40) and np.all((ys > 270) & (ys < 330))
    assert np.median(np.abs(np.diff(ys))) < 3.0


def test_estimate_a_tv_by_hand() -> None:
    # The left border height climbs 2 px per frame and the right one 4 px: 4 / 360 per frame.
    moving = [result(i, 100.0 + 2 * i, 100.0 - 4 * i) for i in range(5)]
    assert estimate_a_tv(moving, "raw") == pytest.approx(4.0 / HEIGHT)
    still = [result(i, 150.0, 170.0) for i in range(5)]
    assert estimate_a_tv(still) == 0.0
    assert np.isnan(estimate_a_tv(still[:1]))
    # The same figure for truth lines.
    lines = [Horizon(WIDTH, HEIGHT, 100.0 + 2 * i, 100.0) for i in range(4)]
    assert truth_a_tv(lines) == pytest.approx(2.0 / HEIGHT)


def test_lane_report_distances() -> None:
    from clients.lanes import LanePoint

    results = [result(i, 180.0, 180.0) for i in range(8)]
    # Points 9 px below a level line at y = 180 (positive: below), one frame without a result.
    points = [LanePoint(i, 300.0, 189.0, 10) for i in range(8)] + [LanePoint(20, 300.0, 0.0, 4)]
    distances = vanishing_point_distances(results, points)
    assert distances == pytest.approx(np.full(8, 9.0 / HEIGHT))
    truth = [Horizon(WIDTH, HEIGHT, 189.0, 189.0)] * 8
    report = lane_report(results, points, HEIGHT, truth)
    assert report["smoothed"]["median"] == pytest.approx(9.0 / HEIGHT)
    assert report["smoothed"]["median_abs_px"] == pytest.approx(9.0)
    assert report["truth"]["median_abs"] == pytest.approx(0.0)
    assert report["point_a_tv"] > 0  # the stray point at frame 20 jumps
    sparse = lane_report(results, points[:1], HEIGHT)
    assert "note" in sparse and "smoothed" not in sparse
