"""docs/results/folds/verticals.py: deviations and the weighted median by hand, and on a drawn
scene of a rolled, pitched camera the edges agree with its own zenith, disagree with a level one by
the roll, and turn a level line onto the true one; too few edges change nothing."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import cv2
import numpy as np
import pytest

from horizon.data.labels import FrameLabel, write_labels
from horizon.geometry import Intrinsics, Pose, horizon_from_pose, max_horizon_error

K = Intrinsics(300.0, 300.0, 330.0, 110.0)
WIDTH, HEIGHT = 640, 240
TRUE = Pose(3.0, 2.0)


@pytest.fixture(scope="module")
def verticals(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("docs/results/folds/verticals.py")


def scene(pose: Pose, count: int = 40, seed: int = 0) -> np.ndarray:
    """Bright 70-px segments at random places, each along the line to the camera's zenith."""
    rng = np.random.default_rng(seed)
    v = K.matrix() @ pose.up()
    image = np.zeros((HEIGHT, WIDTH), dtype=np.uint8)
    for _ in range(count):
        mid = rng.uniform([40, 40], [WIDTH - 40, HEIGHT - 40])
        d = v[:2] - mid * v[2]
        d = 35.0 * d / np.linalg.norm(d)
        a, b = np.round(mid - d).astype(int), np.round(mid + d).astype(int)
        cv2.line(image, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 255, 3)
    return image


def test_deviation_by_hand(verticals: ModuleType) -> None:
    k = K.matrix()
    level = np.array([0.0, -1.0, 0.0])  # zenith at infinity: the image's vertical
    lean = math.tan(math.radians(10.0)) * 100.0
    segments = verticals.Segments(
        np.array([[100.0, 50.0], [100.0, 50.0], [200.0, 50.0]]),
        np.array([[100.0, 150.0], [100.0 + lean, 150.0], [200.0 - lean, 150.0]]),
    )
    dev = np.degrees(verticals.deviations(segments, level, k))
    # vertical: 0; lower end to the right ("\"): +10; lower end to the left ("/"): -10
    assert dev == pytest.approx([0.0, 10.0, -10.0], abs=1e-9)
    # the ends swapped are the same segment
    swapped = verticals.Segments(segments.b, segments.a)
    assert np.degrees(verticals.deviations(swapped, level, k)) == pytest.approx(dev, abs=1e-9)


def test_weighted_median_by_hand(verticals: ModuleType) -> None:
    values = np.array([3.0, 1.0, 2.0])
    assert verticals.weighted_median(values, np.ones(3)) == 2.0
    assert verticals.weighted_median(values, np.array([5.0, 1.0, 1.0])) == 3.0
    with pytest.raises(ValueError):
        verticals.weighted_median(np.array([]), np.array([]))


def test_edges_of_a_rolled_camera_agree_with_its_zenith_not_a_level_one(
    verticals: ModuleType,
) -> None:
    segments = verticals.find_segments(scene(TRUE))
    k = K.matrix()
    own = verticals.residual_roll(segments, TRUE.up(), k)
    level = verticals.residual_roll(segments, Pose(0.0, TRUE.pitch_deg).up(), k, window_deg=12.0)
    assert own is not None and level is not None
    assert abs(own[0]) < 0.2
    assert abs(abs(level[0]) - TRUE.roll_deg) < 0.5
    assert own[1] >= 40  # LSD finds each bright bar's two sides


@pytest.mark.parametrize("start_roll", [0.0, 6.0])
def test_refine_turns_a_wrong_roll_onto_the_true_line(
    verticals: ModuleType, start_roll: float
) -> None:
    segments = verticals.find_segments(scene(TRUE))
    truth = horizon_from_pose(TRUE, K, WIDTH, HEIGHT)
    start = horizon_from_pose(Pose(start_roll, TRUE.pitch_deg), K, WIDTH, HEIGHT)
    turned = verticals.refine(start, K, segments)
    assert max_horizon_error(start, truth) > 0.05
    assert max_horizon_error(turned, truth) < 0.004


def test_too_few_edges_change_nothing(verticals: ModuleType) -> None:
    segments = verticals.find_segments(scene(TRUE, count=1))
    start = horizon_from_pose(Pose(0.0, 2.0), K, WIDTH, HEIGHT)
    assert verticals.residual_roll(segments, Pose(0.0, 2.0).up(), K.matrix()) is None
    turned = verticals.refine(start, K, segments)
    assert turned.y_left == pytest.approx(start.y_left) and turned.y_right == pytest.approx(
        start.y_right
    )


def test_agreement_end_to_end(verticals: ModuleType, tmp_path: Path) -> None:
    folder = tmp_path / "drive"
    folder.mkdir()
    labels = []
    for t in range(3):
        cv2.imwrite(str(folder / f"{t}.png"), scene(TRUE, seed=t))
        labels.append(
            FrameLabel.from_geometry(
                f"{t}.png",
                horizon_from_pose(TRUE, K, WIDTH, HEIGHT),
                K,
                -TRUE.up(),
                sequence="drive",
                frame=t,
                source="drawn",
            )
        )
    write_labels(folder, labels)
    rows = verticals.agreement([tmp_path], window_deg=6.0, min_length=15.0)
    cells = [c.strip() for c in rows[-1].strip("|").split("|")]
    assert cells[0] == "drive" and cells[1] == "3 of 3"
    assert abs(float(cells[2])) < 0.2
    assert abs(abs(float(cells[4])) - TRUE.roll_deg) < 0.5
    assert float(cells[5]) == pytest.approx(TRUE.roll_deg, abs=1e-6)
