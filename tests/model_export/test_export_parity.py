"""Parity: the exported step with its state fed back matches torch at every step; a broken export fails."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import numpy_helper

from model_export.frames import synthetic_frames
from model_export.golden import TinyHorizonNet
from model_export.parity import (
    FP32_TOLERANCE,
    MIN_STEPS,
    StepTrace,
    check_parity,
    compare,
    stream_batch,
)


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    return synthetic_frames(MIN_STEPS, 96, 48, seed=3)[0]


def test_temporal_parity_over_64_steps(
    tiny_temporal: TinyHorizonNet, temporal_onnx: Path, frames: np.ndarray
) -> None:
    report = check_parity(tiny_temporal, temporal_onnx, frames)
    assert report.steps == MIN_STEPS and report.batch == 2
    assert set(report.max_abs) == {
        "omega", "theta", "h_out_0", "c_out_0", "h_out_1", "c_out_1"
    }  # fmt: skip
    assert report.passed, report.format()
    assert report.worst <= FP32_TOLERANCE
    assert "PASS" in report.format()


def test_single_frame_parity(
    tiny_single: TinyHorizonNet, single_onnx: Path, frames: np.ndarray
) -> None:
    report = check_parity(tiny_single, single_onnx, frames[:16], streams=3)
    assert report.passed and set(report.max_abs) == {"omega", "theta"}


def test_a_perturbed_weight_fails_parity(
    tiny_temporal: TinyHorizonNet, temporal_onnx: Path, frames: np.ndarray, tmp_path: Path
) -> None:
    proto = onnx.load(str(temporal_onnx))
    # Scale the largest weight (a ConvLSTM gate conv) by 1%: the drift must show.
    biggest = max(proto.graph.initializer, key=lambda t: int(np.prod(t.dims)))
    values = numpy_helper.to_array(biggest) * np.float32(1.01)
    biggest.CopyFrom(numpy_helper.from_array(values, biggest.name))
    onnx.save_model(proto, str(tmp_path / "broken.onnx"))
    report = check_parity(tiny_temporal, tmp_path / "broken.onnx", frames[:8])
    assert not report.passed
    assert "FAIL" in report.format()


def test_compare_reports_the_worst_step_and_tensor() -> None:
    a = StepTrace(
        {"omega": np.zeros((3, 2), np.float32), "h_out_0": np.zeros((3, 2, 1), np.float32)}
    )
    b = StepTrace(
        {"omega": np.zeros((3, 2), np.float32), "h_out_0": np.zeros((3, 2, 1), np.float32)}
    )
    b.values["h_out_0"][1, 0, 0] = 0.25
    b.values["omega"][2, 1] = -0.5
    report = compare(a, b, tolerance=0.1)
    assert report.max_abs == {"omega": 0.5, "h_out_0": 0.25}
    np.testing.assert_allclose(report.per_step, [0.0, 0.25, 0.5])
    assert not report.passed


def test_nan_never_passes() -> None:
    a = StepTrace({"omega": np.zeros((2, 1), np.float32)})
    b = StepTrace({"omega": np.array([[0.0], [np.nan]], np.float32)})
    assert not compare(a, b).passed


def test_stream_batch_runs_the_sequence_both_ways(frames: np.ndarray) -> None:
    batches = stream_batch(frames[:5], 2)
    assert batches.shape == (5, 2, 48, 96, 3)
    np.testing.assert_array_equal(batches[:, 0], frames[:5])
    np.testing.assert_array_equal(batches[:, 1], frames[:5][::-1])


def test_the_tolerance_is_absolute_up_to_one_and_relative_beyond() -> None:
    # A cell state near 64 differing by 1.7e-4 (22 float32 steps there) passes; the same absolute
    # difference on a value below 1 (omega) fails, and so does a 1e-3 relative drift at 64.
    big = np.full((4, 1, 2), 64.0, np.float32)
    a = StepTrace({"omega": np.full((4, 1), 0.3, np.float32), "c_out_1": big})
    drifted = StepTrace({"omega": a.values["omega"].copy(), "c_out_1": big + np.float32(1.7e-4)})
    report = compare(a, drifted)
    assert report.passed, report.format()
    assert report.max_abs["c_out_1"] > FP32_TOLERANCE
    assert report.max_scaled["c_out_1"] == pytest.approx(1.7e-4 / 64, rel=0.05)

    drifted.values["omega"][3, 0] += np.float32(1.7e-4)
    assert not compare(a, drifted).passed
    relative = StepTrace({"omega": a.values["omega"], "c_out_1": big * np.float32(1.001)})
    assert not compare(a, relative).passed
