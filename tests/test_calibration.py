"""The mount estimator (horizon.calibration): hand-computed Kalman steps, robustness, invariance."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from horizon.calibration import (
    CalibrationError,
    CalibrationParams,
    CalibrationState,
    MountPrior,
    calibrate_sequence,
    frames_to_settle,
    step,
)
from horizon.geometry import Horizon, Intrinsics, Pose, horizon_from_pose

PARAMS = CalibrationParams()


def test_first_step_matches_a_hand_computed_kalman_update() -> None:
    params = replace(PARAMS, time_constant_frames=10.0, warmup_var_factor=0.0)
    state = CalibrationState.start(params, MountPrior(1.0, -2.0, 2.0))
    new, pose = step(state, 3.0, -1.0)
    model = params.angle(0)  # roll
    # Predict: mount var + q; road and error decay to their stationary variances (start there).
    p_m = 4.0 + model.mount_process_var
    p_d, p_e = model.road_var, model.noise_var
    s = p_m + p_d + p_e + model.white_var
    assert model.mount_process_var == pytest.approx(
        (params.road_roll_sd_deg**2 + params.noise_roll_sd_deg**2) / 100.0
    )
    innovation = 3.0 - 1.0
    assert abs(innovation) / math.sqrt(s) < params.huber_sd  # a plain (non-Huber) update
    assert new.roll.mount == pytest.approx(1.0 + p_m / s * innovation)
    assert new.roll.road == pytest.approx(p_d / s * innovation)
    assert new.roll.mount_sd**2 == pytest.approx(p_m - p_m**2 / s)
    assert pose.roll_deg == pytest.approx(new.roll.mount + new.roll.road)
    assert pose.mount_roll_deg == new.roll.mount and pose.frames == 1
    assert state.frames == 0 and state.roll.mount == 1.0  # the old state is untouched


def test_the_first_frames_count_less_while_the_network_warms_up() -> None:
    prior = MountPrior(0.0, 0.0, 2.0)
    cold = CalibrationState.start(replace(PARAMS, warmup_var_factor=0.0), prior)
    warm = CalibrationState.start(replace(PARAMS, warmup_var_factor=16.0), prior)
    model = PARAMS.angle(0)
    p_m = 4.0 + model.mount_process_var
    extra = 16.0 * (model.noise_var + model.white_var)  # at frame 0: exp(0) = 1
    s = p_m + model.road_var + model.noise_var + model.white_var
    assert step(warm, 1.0, 0.0)[0].roll.mount == pytest.approx(p_m / (s + extra))
    assert step(cold, 1.0, 0.0)[0].roll.mount == pytest.approx(p_m / s)


def test_a_constant_measurement_settles_the_mount_there() -> None:
    state = CalibrationState.start()
    for _ in range(400):
        state, pose = step(state, 2.0, -3.0)
    assert pose.mount_roll_deg == pytest.approx(2.0, abs=0.01)
    assert pose.mount_pitch_deg == pytest.approx(-3.0, abs=0.01)
    assert pose.status == "calibrated" and state.status == "calibrated"
    settled = frames_to_settle(calibrate_sequence([_line(2.0, -3.0)] * 400, K)[1])
    assert settled is not None and 100 < settled < 400


def test_huber_gate_and_reopen() -> None:
    rng = np.random.default_rng(0)
    state = CalibrationState.start()
    for _ in range(300):
        state, _ = step(state, float(rng.normal(1.0, 0.5)), float(rng.normal(-1.0, 0.5)))
    learnt = state
    # A wild frame (black or sky-only: the network says anything) is gated.
    gated, pose = step(learnt, 40.0, 30.0)
    assert not pose.accepted and gated.gated_run == 1 and gated.frames == learnt.frames
    assert abs(gated.roll.mount - learnt.roll.mount) < 1e-12
    # A camera moved for good: after reopen_after_frames gated frames the mount re-opens and follows.
    moved = learnt
    for _ in range(PARAMS.reopen_after_frames):
        moved, _ = step(moved, 15.0, 8.0)
    assert moved.frames == 0 and moved.roll.mount_sd == pytest.approx(PARAMS.prior_sd_deg)
    for _ in range(50):
        moved, pose = step(moved, 15.0, 8.0)
    assert pose.mount_roll_deg == pytest.approx(15.0, abs=0.5)


def test_bad_parameters_and_measurements_are_refused() -> None:
    with pytest.raises(CalibrationError, match="time_constant_frames"):
        CalibrationParams(time_constant_frames=0.5)
    with pytest.raises(CalibrationError, match="gate_sd"):
        CalibrationParams(gate_sd=1.0)
    with pytest.raises(CalibrationError, match="sd_deg"):
        MountPrior(sd_deg=0.0)
    with pytest.raises(CalibrationError, match="finite"):
        step(CalibrationState.start(), math.nan, 0.0)


def test_reset_returns_to_the_start_point() -> None:
    start = CalibrationState.start(prior=MountPrior(2.0, 1.0, 0.3))
    state = start
    for _ in range(20):
        state, _ = step(state, 5.0, 5.0)
    assert state.reset() == start


@settings(max_examples=40, deadline=None)
@given(
    roll=st.floats(-20, 20),
    pitch=st.floats(-20, 20),
    bad_roll=st.floats(-80, 80),
    bad_pitch=st.floats(-80, 80),
    seed=st.integers(0, 2**16),
)
def test_no_single_frame_moves_a_learnt_mount_by_its_sd(
    roll: float, pitch: float, bad_roll: float, bad_pitch: float, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    state = CalibrationState.start()
    for _ in range(PARAMS.gate_after_frames + 5):
        state, _ = step(state, roll + float(rng.normal(0, 0.7)), pitch + float(rng.normal(0, 0.6)))
    new, _ = step(state, bad_roll, bad_pitch)
    assert abs(new.roll.mount - state.roll.mount) <= state.roll.mount_sd
    assert abs(new.pitch.mount - state.pitch.mount) <= state.pitch.mount_sd


K = Intrinsics.default_for(640, 360)


def _line(
    roll: float, pitch: float, k: Intrinsics = K, width: float = 640, height: float = 360
) -> Horizon:
    return horizon_from_pose(Pose(roll, pitch), k, width, height)


@settings(max_examples=15, deadline=None)
@given(
    scale=st.floats(0.25, 4.0),
    x0=st.floats(-100, 100),
    y0=st.floats(-60, 60),
    seed=st.integers(0, 2**16),
)
def test_independent_of_image_size_and_crop(scale: float, x0: float, y0: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    poses = rng.normal([1.0, -2.0], [1.0, 1.0], size=(25, 2))
    lines = [_line(r, p) for r, p in poses]
    base, _ = calibrate_sequence(lines, K)
    # The same camera seen in a resized and cropped image, with its intrinsics moved alike.
    width, height = 640 * scale, 360 * scale
    k2 = K.affine(scale, scale, -x0, -y0)
    moved = [h.resize(width, height).crop(x0, y0, width, height) for h in lines]
    other, _ = calibrate_sequence(moved, k2)
    for a, b in zip(base, other, strict=True):
        expected = a.resize(width, height).crop(x0, y0, width, height)
        assert (b.y_left, b.y_right) == pytest.approx(
            (expected.y_left, expected.y_right), abs=1e-6 * height
        )
        assert _pose_of(a, K) == pytest.approx(_pose_of(b, k2), abs=1e-6)


def _pose_of(line: Horizon, k: Intrinsics) -> tuple[float, float]:
    from horizon.calibration import measure

    pose = measure(line, k)
    return pose.roll_deg, pose.pitch_deg


def test_evaluate_gains_a_calibrated_row_with_bias_and_settling(tmp_path: Path) -> None:
    from test_evaluation import ConstantPredictor, _write_pitch_dataset

    from horizon import evaluation

    data = _write_pitch_dataset(tmp_path / "data", [[2.0] * 12, [1.0] * 5])
    doc = evaluation.evaluate_methods(
        str(data),
        ConstantPredictor(),
        tmp_path / "out",
        max_plots=0,
        calibration=CalibrationParams(),
    )
    raw, calibrated = doc["methods"]["model"], doc["methods"]["model_calibrated"]
    # A constant line is a constant measurement: the calibrated line is that line.
    assert calibrated["mse"] == pytest.approx(raw["mse"], rel=1e-6)
    # The centre line lies above the truth (pitch > 0 puts the horizon below the centre).
    assert raw["bias_left"] < 0 and raw["bias_left"] == pytest.approx(raw["bias_right"])
    assert set(doc["calibration"]["settle_frames"].values()) == {None}  # 12 frames: too few
    table = (tmp_path / "out" / "table.md").read_text()
    assert "calibration (mount τ=200 frames)" in table and "stays above 0.5°" in table
    assert "model_calibrated_y_left" in (tmp_path / "out" / "per_frame.csv").read_text()


def test_horizon_evaluate_has_calibration_on_by_default() -> None:
    from horizon import evaluation

    parse = evaluation.build_parser().parse_args
    base = ["--model", "m.onnx", "--data", "d", "--out", "o"]
    assert not parse(base).no_calibration
    assert parse(base).calibration_time_constant == CalibrationParams().time_constant_frames
    assert parse([*base, "--no-calibration"]).no_calibration
