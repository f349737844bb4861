"""StreamState driven without sockets: the estimator's numbers, smoothing, reset, failure atomicity."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from service_harness import Reference, png_frames

from horizon.geometry import GeometryError, Horizon, Intrinsics, pose_from_horizon
from service.engine import Engine, StepResult
from service.stream import StreamState, process_frame


def _stream(engine: Engine, **kwargs: object) -> StreamState:
    return StreamState("s", "t", engine.zero_state(), **kwargs)  # type: ignore[arg-type]


def test_stream_equals_model_stepped_by_hand(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal"])
    reference = Reference(toy_models["temporal"])
    stream = _stream(engine)
    frames, _ = png_frames(6, 640, 480, seed=1)
    for index, rgb in enumerate(frames):
        estimate = process_frame(engine, stream, rgb)
        expected = reference.step(rgb)
        assert estimate.frame == index
        assert estimate.raw.y_left == pytest.approx(expected.y_left, abs=1e-9)
        assert estimate.raw.y_right == pytest.approx(expected.y_right, abs=1e-9)
    assert stream.frames_processed == 6


def test_state_matters_and_reset_restarts(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal"])
    stream = _stream(engine, smoothing=0.2)  # below 1/2, so the warm start shows
    frames, _ = png_frames(3, 320, 240, seed=2)
    first = [process_frame(engine, stream, f).raw for f in frames]
    again = process_frame(engine, stream, frames[0]).raw
    assert again.y_left != pytest.approx(first[0].y_left, abs=1e-6)  # the state changed it
    stream.reset()
    after_reset = process_frame(engine, stream, frames[0])
    assert after_reset.raw == first[0]
    assert after_reset.smoothed == first[0]  # smoothing restarts too
    assert after_reset.frame == 4  # frame numbers continue
    # ... and so does its warm start: the next smoothed line is the mean of the two (weight 1/2,
    # where a count carried over from before the reset would give max(0.2, 1/5) = 0.2)
    second = process_frame(engine, stream, frames[1])
    mean_offset = (after_reset.raw.offset + second.raw.offset) / 2
    assert second.smoothed.offset == pytest.approx(mean_offset, abs=1e-12)


def test_smoothing_is_a_warm_started_exponential_average_of_the_normalised_line(
    toy_models: dict[str, Path],
) -> None:
    engine = Engine(toy_models["temporal"])
    alpha = 0.3  # weights 1, 1/2, 1/3 (the running mean), then 0.3
    stream = _stream(engine, smoothing=alpha)
    frames, _ = png_frames(6, 1242, 375, seed=3)
    state: tuple[float, float] | None = None
    for rgb, w in zip(frames, [1.0, 1 / 2, 1 / 3, 0.3, 0.3, 0.3], strict=True):
        estimate = process_frame(engine, stream, rgb)
        x = (estimate.raw.offset, estimate.raw.slope)
        state = (
            x
            if state is None
            else (
                w * x[0] + (1 - w) * state[0],
                w * x[1] + (1 - w) * state[1],
            )
        )
        expected = Horizon.from_normalized(*state, 1242, 375)
        assert estimate.smoothed.y_left == pytest.approx(expected.y_left, abs=1e-9)
        assert estimate.smoothed.y_right == pytest.approx(expected.y_right, abs=1e-9)
        # Pose from the smoothed line and the default intrinsics.
        pose = pose_from_horizon(estimate.smoothed, Intrinsics.default_for(1242, 375))
        assert estimate.pose.roll_deg == pytest.approx(pose.roll_deg)
        assert estimate.pose.pitch_deg == pytest.approx(pose.pitch_deg)


def test_smoothing_one_is_off(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal"])
    stream = _stream(engine, smoothing=1.0)
    for rgb in png_frames(3, 200, 100)[0]:
        estimate = process_frame(engine, stream, rgb)
        assert estimate.smoothed.y_left == pytest.approx(estimate.raw.y_left, abs=1e-9)


def test_default_intrinsics_are_60_degrees_centred(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal"])
    stream = _stream(engine)
    k = stream.intrinsics_for(1280, 720)
    assert (k.cx, k.cy) == (640, 360)
    assert k.fx == k.fy == pytest.approx(640 / math.tan(math.radians(30)))
    given = Intrinsics(700, 710, 600, 180)
    stream.configure(intrinsics=given)
    assert stream.intrinsics_for(1280, 720) == given
    stream.configure(intrinsics=None)
    assert stream.intrinsics_for(1280, 720) == k


def test_a_bad_model_output_leaves_the_stream_untouched(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal"])
    stream = _stream(engine)
    rgb = png_frames(1, 320, 240)[0][0]
    process_frame(engine, stream, rgb)
    before = [a.copy() for a in stream.recurrent]
    fit = engine.fit_for(320, 240)
    with pytest.raises(GeometryError):
        stream.observe(1, fit, StepResult(float("nan"), 0.0, engine.zero_state()))
    bad_state = tuple(np.full_like(a, np.nan) for a in before)
    with pytest.raises(GeometryError):
        stream.observe(1, fit, StepResult(0.0, 0.0, bad_state))
    assert all(np.array_equal(a, b) for a, b in zip(stream.recurrent, before, strict=True))
    assert stream.frames_processed == 1


def test_smoothing_must_be_in_range(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal"])
    with pytest.raises(ValueError, match="smoothing"):
        _stream(engine, smoothing=0.0)
    with pytest.raises(ValueError, match="smoothing"):
        _stream(engine).configure(smoothing=1.5)
