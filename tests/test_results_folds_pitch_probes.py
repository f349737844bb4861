"""docs/results/folds/vertical_pitch.py and horizon_vp.py, the two probes of a still's pitch: on
exact segments of a known camera each finds the pitch it was moved away from, and each leaves a
start alone where there is nothing to read."""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType

import numpy as np
import pytest

from horizon.edges import Segments
from horizon.geometry import Intrinsics, Pose, horizon_from_pose

K = Intrinsics(300.0, 300.0, 320.0, 120.0)
WIDTH, HEIGHT = 640, 240


@pytest.fixture(scope="module")
def vertical_pitch(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("docs/results/folds/vertical_pitch.py")


@pytest.fixture(scope="module")
def horizon_vp(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("docs/results/folds/horizon_vp.py")


def towards(point: np.ndarray, count: int, length: float, seed: int) -> Segments:
    """``count`` segments at random midpoints, each along the line to the homogeneous ``point``."""
    rng = np.random.default_rng(seed)
    mid = rng.uniform([40.0, 40.0], [WIDTH - 40.0, HEIGHT - 40.0], size=(count, 2))
    d = point[None, :2] - mid * point[2]
    d = 0.5 * length * d / np.linalg.norm(d, axis=1, keepdims=True)
    return Segments(mid - d, mid + d)


@pytest.mark.parametrize("moved", [-1.5, 1.0])
def test_the_verticals_fit_finds_a_moved_pitch_back(
    vertical_pitch: ModuleType, moved: float
) -> None:
    # a strongly pitched camera, so the keystone is large; exact segments to its zenith
    true = Pose(3.0, 6.0)
    segments = towards(K.matrix() @ true.up(), 60, 40.0, seed=1)
    start = Pose(true.roll_deg + 0.5, true.pitch_deg + moved)
    found, used = vertical_pitch.fit_pose(start, segments, K.matrix(), 6.0, 3.0, 2.0)
    assert used == 60
    assert found.pitch_deg == pytest.approx(true.pitch_deg, abs=0.06)
    assert found.roll_deg == pytest.approx(true.roll_deg, abs=0.06)


def test_the_verticals_fit_leaves_a_start_with_too_few_segments(vertical_pitch: ModuleType) -> None:
    segments = towards(K.matrix() @ Pose(0.0, 6.0).up(), 4, 40.0, seed=2)
    start = Pose(1.0, 4.0)
    assert vertical_pitch.fit_pose(start, segments, K.matrix(), 6.0, 3.0, 2.0) == (start, 0)


def test_the_horizon_vanishing_point_finds_the_offset(horizon_vp: ModuleType) -> None:
    true = Pose(2.0, 1.0)
    truth = horizon_from_pose(true, K, WIDTH, HEIGHT)
    x = 450.0
    point = np.array([x, float(truth.y_at(x)), 1.0])
    segments = towards(point, 30, 20.0, seed=3)
    start = truth.affine(1.0, 1.0, 0.0, 12.0, WIDTH, HEIGHT)  # the same slope, 12 px too low
    shifts = np.arange(-20.0, 20.5, 1.0)
    support, best_x = horizon_vp.offset_scores(start, segments, shifts, 1.0, true.up(), K.matrix())
    j = int(np.argmax(support))
    assert shifts[j] == pytest.approx(-12.0, abs=1.0)
    assert best_x[j] == pytest.approx(x, abs=10.0)
    # a clear peak: offsets 6 px or more away gather under half as much
    assert support[j] > 2.0 * support[np.abs(shifts - shifts[j]) >= 6.0].max()


def test_the_horizon_vanishing_point_ignores_verticals(horizon_vp: ModuleType) -> None:
    true = Pose(2.0, 1.0)
    start = horizon_from_pose(true, K, WIDTH, HEIGHT)
    verticals = towards(K.matrix() @ true.up(), 30, 40.0, seed=4)
    support, _ = horizon_vp.offset_scores(
        start, verticals, np.arange(-5.0, 5.5, 1.0), 1.0, true.up(), K.matrix()
    )
    assert np.all(support == 0.0)
