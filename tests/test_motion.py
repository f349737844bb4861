"""``horizon.motion``: the focus of expansion of two frames of a moving camera lies on its horizon.

The frames are ray-cast streets (``tests/service/service_models.py``'s ``travel_frame``: a
textured ground and two walls) seen by a camera of known roll, pitch and yaw driving along a level
road, so the epipole's truth is ``K R z`` and the horizon's is ``K^-T R up``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from horizon.calibration import CalibrationParams
from horizon.data.labels import FrameLabel, write_labels
from horizon.geometry import Horizon, Intrinsics, horizon_from_up, max_horizon_error
from horizon.motion import WIDTH, Epipole, epipole, reduce, through

K = np.array([[250.0, 0.0, 160.0], [0.0, 250.0, 60.0], [0.0, 0.0, 1.0]])
W, H = 320, 120


@pytest.fixture(scope="module")
def street(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("tests/service/service_models.py")


def _grey(rgb: np.ndarray) -> np.ndarray:
    return np.asarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), dtype=np.uint8)


def _truth(rotation: np.ndarray) -> tuple[np.ndarray, Horizon]:
    """The true epipole of travel along the world's +z, and the true horizon."""
    e = K @ rotation @ np.array([0.0, 0.0, 1.0])
    up = rotation @ np.array([0.0, -1.0, 0.0])
    intrinsics = Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    return e[:2] / e[2], horizon_from_up(up, intrinsics, W, H)


def _distance_to(line: Horizon, x: float, y: float) -> float:
    """Vertical distance (pixels) of ``(x, y)`` from ``line``."""
    return abs(y - (line.y_left + x * (line.y_right - line.y_left) / line.width))


# derandomized: a single pair's epipole is a noisy estimate (over 450 random drives its distance
# to the horizon was a median 1.7 px of 120, 99 % under 5.4, at most 7.4), so the bound below has a
# margin; a pitch of 2.2 degrees or more moves the horizon past it
@settings(max_examples=20, deadline=None, derandomize=True)
@given(
    roll=st.floats(-8.0, 8.0),
    pitch=st.floats(-6.0, 6.0),
    yaw=st.floats(-10.0, 10.0),
    step=st.floats(0.8, 1.5),
)
def test_the_epipole_of_a_level_drive_lies_on_the_horizon(
    street: ModuleType, roll: float, pitch: float, yaw: float, step: float
) -> None:
    rotation = street.camera_rotation(roll, pitch, yaw)
    earlier = _grey(street.travel_frame(rotation, K, W, H, (0.0, 0.0, 0.0)))
    later = _grey(street.travel_frame(rotation, K, W, H, (0.0, 0.0, step)))
    found = epipole(earlier, later)
    assert found is not None
    (x, _), horizon = _truth(rotation)
    # along the line the point may wander (forward motion fixes it worst there); off it, not
    assert abs(found.x - x) < 0.1 * W
    assert _distance_to(horizon, found.x, found.y) < 0.08 * H
    # so a line of the right slope moved through it is the horizon
    moved = through(Horizon(W, H, 10.0, 10.0 + horizon.y_right - horizon.y_left), found.x, found.y)
    assert max_horizon_error(moved, horizon) < 0.09


def test_a_turn_on_the_spot_or_a_still_camera_gives_no_epipole(street: ModuleType) -> None:
    level = _grey(street.travel_frame(street.camera_rotation(0, 0, 0), K, W, H, (0, 0, 0)))
    turned = _grey(street.travel_frame(street.camera_rotation(1, 1, 2), K, W, H, (0, 0, 0)))
    assert epipole(level, turned) is None  # one homography carries every track: no parallax
    assert epipole(level, level) is None  # nothing moved
    blank = np.full((H, W), 128, dtype=np.uint8)
    assert epipole(blank, blank) is None  # nothing to track


def test_frames_of_two_sizes_are_refused() -> None:
    with pytest.raises(ValueError, match="one size"):
        epipole(np.zeros((120, 320), np.uint8), np.zeros((120, 321), np.uint8))


def test_reduce_keeps_the_aspect_and_leaves_small_frames_alone() -> None:
    small = np.zeros((100, WIDTH), np.uint8)
    assert reduce(small) is small
    assert reduce(np.zeros((375, 1242), np.uint8)).shape == (97, WIDTH)
    with pytest.raises(ValueError, match="grey"):
        reduce(np.zeros((10, 10, 3), np.uint8))


def test_through_and_scaled_by_hand() -> None:
    line = Horizon(200, 100, 40.0, 60.0)  # slope 0.1
    moved = through(line, 100.0, 20.0)
    assert (moved.y_left, moved.y_right) == pytest.approx((10.0, 30.0))
    # pixel centres kept: (x + 0.5) * 2 - 0.5
    assert Epipole(10.0, 4.0, 30, 40).scaled(2.0, 2.0) == Epipole(20.5, 8.5, 30, 40)


def write_street_dataset(street: ModuleType, root: Path, frames: int = 10) -> Path:
    """``root/street``: a camera pitched 4 degrees down driving 1 m per frame, labelled exactly."""
    folder = root / "street"
    folder.mkdir(parents=True)
    rotation = street.camera_rotation(0.0, -4.0, 0.0)
    _, horizon = _truth(rotation)
    up = rotation @ np.array([0.0, -1.0, 0.0])
    intrinsics = Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    labels = []
    for t in range(frames):
        rgb = street.travel_frame(rotation, K, W, H, (0.0, 0.0, float(t)))
        cv2.imwrite(str(folder / f"{t:03d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        labels.append(
            FrameLabel.from_geometry(
                f"{t:03d}.png", horizon, intrinsics, -up, sequence="street", frame=t, source="test"
            )
        )
    write_labels(folder, labels)
    return root


def test_evaluate_gains_a_motion_row_that_reads_the_pitch_the_network_misses(
    street: ModuleType, tmp_path: Path
) -> None:
    from test_evaluation import ConstantPredictor

    from horizon import evaluation

    # A level centre line on frames of a camera pitched 4 degrees: the epipoles move it
    data = write_street_dataset(street, tmp_path / "data")
    doc = evaluation.evaluate_methods(
        str(data),
        ConstantPredictor(),
        tmp_path / "out",
        max_plots=0,
        calibration=CalibrationParams(),
        motion=True,
    )
    plain, moved = doc["methods"]["model_calibrated"], doc["methods"]["model_calibrated_motion"]
    assert list(doc["calibration"]["epipole_frames"].values()) == [9]  # all but the first frame
    assert moved["mean_error"] < 0.5 * plain["mean_error"]
    assert math.isfinite(moved["auc_horizon"]) and moved["auc_horizon"] > plain["auc_horizon"]
    assert "motion + calibration" in (tmp_path / "out" / "table.md").read_text()
