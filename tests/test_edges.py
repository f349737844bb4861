"""horizon.edges: deviations and the weighted median by hand; on drawn scenes of rolled, pitched
cameras the edges agree with the camera's own zenith, disagree with a level one by the roll, and
turn a wrong roll onto the true line (a property over poses); too few edges change nothing; a
frame reduced for the detector gives its segments in the frame's own pixels."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from horizon.calibration import CalibrationParams
from horizon.data.labels import FrameLabel, write_labels
from horizon.edges import (
    Segments,
    deviations,
    find_segments,
    refine,
    residual_roll,
    weighted_median,
)
from horizon.geometry import Intrinsics, Pose, horizon_from_pose, max_horizon_error

K = Intrinsics(300.0, 300.0, 330.0, 110.0)
WIDTH, HEIGHT = 640, 240


def scene(
    pose: Pose, count: int = 40, seed: int = 0, k: Intrinsics = K, scale: int = 1
) -> np.ndarray:
    """Bright 70-px bars (times ``scale``) at random places, each along the line to the camera's
    zenith, in a ``scale`` times larger image of intrinsics ``k`` (already scaled)."""
    rng = np.random.default_rng(seed)
    v = k.matrix() @ pose.up()
    width, height = WIDTH * scale, HEIGHT * scale
    image = np.zeros((height, width), dtype=np.uint8)
    margin = 40 * scale
    for _ in range(count):
        mid = rng.uniform([margin, margin], [width - margin, height - margin])
        d = v[:2] - mid * v[2]
        d = 35.0 * scale * d / np.linalg.norm(d)
        # sub-pixel ends (shift=4: coordinates in 1/16 px), so the drawn direction is exact
        a, b = np.round(16 * (mid - d)).astype(int), np.round(16 * (mid + d)).astype(int)
        cv2.line(
            image, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 255, 3 * scale, cv2.LINE_AA, 4
        )
    return image


def test_deviation_by_hand() -> None:
    level = np.array([0.0, -1.0, 0.0])  # zenith at infinity: the image's vertical
    lean = math.tan(math.radians(10.0)) * 100.0
    segments = Segments(
        np.array([[100.0, 50.0], [100.0, 50.0], [200.0, 50.0]]),
        np.array([[100.0, 150.0], [100.0 + lean, 150.0], [200.0 - lean, 150.0]]),
    )
    dev = np.degrees(deviations(segments, level, K.matrix()))
    # vertical: 0; lower end to the right ("\"): +10; lower end to the left ("/"): -10
    assert dev == pytest.approx([0.0, 10.0, -10.0], abs=1e-9)
    swapped = Segments(segments.b, segments.a)  # the same segments, ends swapped
    assert np.degrees(deviations(swapped, level, K.matrix())) == pytest.approx(dev, abs=1e-9)
    # a zenith at a finite point: a segment pointing at it deviates by 0 wherever it is
    v = np.array([330.0, -900.0, 1.0])
    up = np.linalg.solve(K.matrix(), v)
    a = np.array([[100.0, 200.0], [600.0, 150.0]])
    b = a + 0.1 * (v[:2] - a)
    assert np.degrees(deviations(Segments(a, b), up, K.matrix())) == pytest.approx([0, 0], abs=1e-9)


def test_weighted_median_by_hand() -> None:
    values = np.array([3.0, 1.0, 2.0])
    assert weighted_median(values, np.ones(3)) == 2.0
    assert weighted_median(values, np.array([5.0, 1.0, 1.0])) == 3.0
    with pytest.raises(ValueError):
        weighted_median(np.array([]), np.array([]))


def test_edges_of_a_rolled_camera_agree_with_its_zenith_not_a_level_one() -> None:
    true = Pose(3.0, 2.0)
    segments = find_segments(scene(true))
    own = residual_roll(segments, true.up(), K.matrix())
    level = residual_roll(segments, Pose(0.0, 2.0).up(), K.matrix(), window_deg=12.0)
    assert own is not None and level is not None
    assert abs(own[0]) < 0.2
    assert abs(abs(level[0]) - 3.0) < 0.5
    assert own[1] >= 40  # LSD finds each bright bar's two sides


@settings(max_examples=12, deadline=None)
@given(
    roll=st.floats(-8.0, 8.0),
    pitch=st.floats(-6.0, 6.0),
    error=st.floats(-4.0, 4.0).filter(lambda e: abs(e) > 1.0),
    seed=st.integers(0, 3),
)
def test_refine_turns_a_wrong_roll_onto_the_true_line(
    roll: float, pitch: float, error: float, seed: int
) -> None:
    true = Pose(roll, pitch)
    segments = find_segments(scene(true, seed=seed))
    truth = horizon_from_pose(true, K, WIDTH, HEIGHT)
    start = horizon_from_pose(Pose(roll + error, pitch), K, WIDTH, HEIGHT)
    turn = refine(start, K, segments)
    assert turn.segments >= 5
    assert turn.turn_deg == pytest.approx(-error, abs=0.3)
    assert max_horizon_error(turn.horizon, truth) < 0.2 * max_horizon_error(start, truth)
    assert max_horizon_error(turn.horizon, truth) < 0.006


def test_too_few_edges_change_nothing() -> None:
    start = horizon_from_pose(Pose(0.0, 2.0), K, WIDTH, HEIGHT)
    for image in (scene(Pose(3.0, 2.0), count=1), np.zeros((HEIGHT, WIDTH, 3), np.uint8)):
        segments = find_segments(image)
        assert residual_roll(segments, Pose(0.0, 2.0).up(), K.matrix()) is None
        turn = refine(start, K, segments)
        assert turn.horizon == start and turn.segments == 0 and turn.turn_deg == 0.0


def test_a_reduced_frame_gives_segments_in_its_own_pixels() -> None:
    true = Pose(-4.0, 1.0)
    k2 = Intrinsics(600.0, 600.0, 660.5, 220.5)  # K of the 2x frame, pixel centres kept
    large = scene(true, k=k2, scale=2)
    segments = find_segments(large)  # 1280 wide: detected at 640
    assert segments.a.max() > WIDTH  # in the 2x frame's pixels
    own = residual_roll(segments, true.up(), k2.matrix())
    assert own is not None and abs(own[0]) < 0.2
    turn = refine(horizon_from_pose(Pose(-1.0, 1.0), k2, 2 * WIDTH, 2 * HEIGHT), k2, segments)
    truth = horizon_from_pose(true, k2, 2 * WIDTH, 2 * HEIGHT)
    assert max_horizon_error(turn.horizon, truth) < 0.006


def test_segments_reject_mismatched_ends() -> None:
    with pytest.raises(ValueError, match="two"):
        Segments(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="image"):
        find_segments(np.zeros((2, 2, 2, 2), np.uint8))


def write_drawn_dataset(root: Path, pose: Pose, frames: int) -> Path:
    """``root/drawn``: ``frames`` drawn frames of a camera at ``pose``, labelled exactly."""
    folder = root / "drawn"
    folder.mkdir(parents=True)
    labels = []
    for t in range(frames):
        cv2.imwrite(str(folder / f"{t:03d}.png"), scene(pose, seed=t))
        labels.append(
            FrameLabel.from_geometry(
                f"{t:03d}.png",
                horizon_from_pose(pose, K, WIDTH, HEIGHT),
                K,
                -pose.up(),
                sequence="drawn",
                frame=t,
                source="test",
            )
        )
    write_labels(folder, labels)
    return root


def test_evaluate_gains_an_edges_row_that_reads_the_roll_the_network_misses(
    tmp_path: Path,
) -> None:
    from test_evaluation import ConstantPredictor, _write_pitch_dataset

    from horizon import evaluation

    # A level centre line on frames of a camera rolled by 4 degrees: the edges turn it
    drawn = write_drawn_dataset(tmp_path / "drawn", Pose(4.0, 0.0), frames=6)
    doc = evaluation.evaluate_methods(
        str(drawn),
        ConstantPredictor(),
        tmp_path / "out",
        max_plots=0,
        calibration=CalibrationParams(),
        edges=True,
    )
    plain, edges = doc["methods"]["model_calibrated"], doc["methods"]["model_calibrated_edges"]
    tilt = abs(plain["bias_right"] - plain["bias_left"])
    assert tilt > 0.1  # 640 * tan(4 deg) / 240
    assert abs(edges["bias_right"] - edges["bias_left"]) < 0.25 * tilt
    assert edges["mse"] < 0.25 * plain["mse"]
    assert "edges + calibration" in (tmp_path / "out" / "table.md").read_text()
    assert set(doc["calibration"]["settle_frames_edges"]) == set(
        doc["calibration"]["settle_frames"]
    )

    # Frames with no edges (noise): the edges row is the calibrated row; --no-edges drops it
    noise = _write_pitch_dataset(tmp_path / "noise", [[2.0] * 4])
    doc = evaluation.evaluate_methods(
        str(noise),
        ConstantPredictor(),
        tmp_path / "o2",
        max_plots=0,
        calibration=CalibrationParams(),
        edges=True,
    )
    assert doc["methods"]["model_calibrated_edges"]["mse"] == pytest.approx(
        doc["methods"]["model_calibrated"]["mse"], rel=1e-9
    )
    parse = evaluation.build_parser().parse_args
    base = ["--model", "m.onnx", "--data", "d", "--out", "o"]
    assert not parse(base).no_edges and parse([*base, "--no-edges"]).no_edges
