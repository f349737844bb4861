"""Motion in the service (``calibration.motion``): the stream moves the line it feeds its mount
estimator through the focus of expansion of its previous answered frame and this one; the raw
and smoothed lines stay the network's; answers carry ``motion``; a bad frame or a reset never
leaves a stale previous frame; ``config`` and a setting turn it off and on."""

from __future__ import annotations

import asyncio
import json
from typing import Any

import cv2
import numpy as np
import pytest
from service_harness import make_settings, running_server, stream_images, ws_url
from service_models import camera_rotation, encode, travel_frame
from websockets.asyncio.client import connect

from horizon.calibration import CalibrationParams, CalibrationState, step
from horizon.geometry import Intrinsics, Pose, up_from_horizon
from horizon.motion import WIDTH, epipole, through
from service.app import create_app
from service.engine import Engine
from service.images import ImageHeader
from service.stream import StreamState, process_frame

K = np.array([[250.0, 0.0, 160.0], [0.0, 250.0, 60.0], [0.0, 0.0, 1.0]])
INTRINSICS = Intrinsics(250.0, 250.0, 160.0, 60.0)
# the camera looks 4 degrees down (camera_rotation's pitch +4): its horizon sits 17.5 px above
# the centre row; TRUE is that pose in horizon.geometry's conventions
PITCH = 4.0
TRUE = Pose.from_up(camera_rotation(0.0, PITCH, 0.0) @ np.array([0.0, -1.0, 0.0]))


def drive(count: int, width: int = 320, height: int = 120, scale: float = 1.0) -> list[np.ndarray]:
    """``count`` frames of a camera pitched PITCH driving 1 m per frame down a level street."""
    k = K.copy()
    k[:2] *= scale
    rotation = camera_rotation(0.0, PITCH, 0.0)
    return [travel_frame(rotation, k, width, height, (0.0, 0.0, float(t))) for t in range(count)]


def _stream(engine: Engine, **kwargs: Any) -> StreamState:
    return StreamState(
        "s", "t", engine.zero_state(), intrinsics=INTRINSICS, calibration=CalibrationParams(),
        edges=False, **kwargs,
    )  # fmt: skip


def test_the_stream_feeds_the_line_through_the_focus_of_expansion(
    toy_models: dict[str, Any],
) -> None:
    engine = Engine(toy_models["temporal"])
    frames = drive(6)
    moving, still = _stream(engine), _stream(engine, motion=False)
    state, earlier = CalibrationState.start(), None
    for rgb in frames:
        estimate = process_frame(engine, moving, rgb)
        plain = process_frame(engine, still, rgb)
        assert estimate.raw == plain.raw and estimate.smoothed == plain.smoothed
        grey = np.asarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), dtype=np.uint8)
        point = None if earlier is None else epipole(earlier, grey)
        assert estimate.motion is (point is not None) and plain.motion is None
        line = estimate.raw if point is None else through(estimate.raw, point.x, point.y)
        measured = Pose.from_up(up_from_horizon(line, INTRINSICS))
        state, pose = step(state, measured.roll_deg, measured.pitch_deg)
        assert estimate.mount == pose
        earlier = grey
    assert moving.calibration == state
    assert estimate.motion is True
    # The toy network does not see the pitch; the direction of travel does.
    assert estimate.mount is not None and plain.mount is not None
    assert abs(estimate.mount.pitch_deg - TRUE.pitch_deg) < 1.0
    assert abs(plain.mount.pitch_deg - TRUE.pitch_deg) > 2.0


def test_a_reset_forgets_the_previous_frame(toy_models: dict[str, Any]) -> None:
    engine = Engine(toy_models["temporal"])
    stream = _stream(engine)
    first, second, third = drive(3)
    assert process_frame(engine, stream, first).motion is False
    assert process_frame(engine, stream, second).motion is True
    stream.reset()
    assert process_frame(engine, stream, third).motion is False  # no previous frame after a reset
    stream.configure_calibration(motion=False)
    assert stream.epipole_for(np.zeros((120, 320), np.uint8)) is None and not stream.uses_motion


def test_a_reduced_jpeg_decode_keeps_the_grey_frame_at_least_the_tracking_width(
    toy_models: dict[str, Any],
) -> None:
    engine = Engine(toy_models["temporal"])
    frames = drive(2, 1280, 480, scale=4.0)
    header = ImageHeader("jpeg", 1280, 480)
    prepared = [
        engine.prepare_encoded(encode(f, ".jpg", quality=95), header, reduce=True, motion=True)
        for f in frames
    ]
    # the toy input would allow a reduction of 8; the tracks keep the decode 320 wide
    assert prepared[0].reduction == 4 and prepared[0].motion is not None
    assert prepared[0].motion.shape == (120, WIDTH)
    plain = engine.prepare_encoded(encode(frames[0], ".jpg"), header, reduce=True)
    assert plain.motion is None and plain.reduction == 8
    stream = _stream(engine)
    answers = []
    for p in prepared:
        (result,) = engine.run([p.image], [stream.state_for(p.input_size)])
        point = stream.epipole_for(p.motion)
        answers.append(stream.observe(len(answers), p.fit, result, None, p.motion, point))
        if point is not None:
            sent = point.scaled(1280 / WIDTH, 480 / 120)
            # in the sent frame's pixels: the horizon 4 x 17.5 px above the centre row
            assert abs(sent.y - (239.5 - 4 * 250 * np.tan(np.radians(PITCH)))) < 0.03 * 480
    assert [a.motion for a in answers] == [False, True]


def test_motion_over_real_sockets(toy_models: dict[str, Any]) -> None:
    settings = make_settings(toy_models["temporal"], calibration_edges=False)
    encoded = [encode(f) for f in drive(4)]

    async def run(url: str) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        async with connect(url, max_size=None) as ws:
            await ws.send(json.dumps({"type": "start"}))
            assert json.loads(await ws.recv())["type"] == "started"
            for message in (encoded[0], encoded[1], b"\x89PNG but not one", encoded[2]):
                await ws.send(message)
                out.append(json.loads(await ws.recv()))
            await ws.send(json.dumps({"type": "config", "calibration": {"motion": False}}))
            out.append(json.loads(await ws.recv()))
            await ws.send(encoded[3])
            out.append(json.loads(await ws.recv()))
        return out

    with running_server(create_app(settings), settings) as (base, _):
        first, second, bad, third, off, plain = asyncio.run(asyncio.wait_for(run(ws_url(base)), 30))
    assert first["motion"] is False and second["motion"] is True
    assert bad["type"] == "error"
    # the bad frame did not replace the previous frame: the third is tracked from the second
    assert third["motion"] is True and third["mount"]["frames"] == 3
    assert off["calibration"]["motion"] is False and "motion" not in plain

    # A setting turns motion off for every stream; a stream may turn it on.
    settings = make_settings(toy_models["temporal"], calibration_motion=False)
    with running_server(create_app(settings), settings) as (base, _):
        _, answers = asyncio.run(stream_images(ws_url(base), encoded[:2]))
        _, opted = asyncio.run(
            stream_images(ws_url(base), encoded[:2], start={"calibration": {"motion": True}})
        )
    assert "motion" not in answers[1] and "mount" in answers[1]
    assert [a["motion"] for a in opted] == [False, True]


@pytest.mark.parametrize("motion", [True, False])
def test_calibration_off_means_no_motion(toy_models: dict[str, Any], motion: bool) -> None:
    engine = Engine(toy_models["temporal"])
    stream = StreamState("s", "t", engine.zero_state(), calibration=None, motion=motion)
    assert not stream.uses_motion
    for rgb in drive(2):
        estimate = process_frame(engine, stream, rgb)
        assert estimate.motion is None and estimate.mount is None


def test_frames_pair_across_a_resolution_change_but_not_an_aspect_change(
    toy_models: dict[str, Any],
) -> None:
    engine = Engine(toy_models["temporal"])
    stream = _stream(engine)
    small = drive(2)
    # twice the resolution of the same view: tracked at 320 wide it pairs with the small frame
    large = drive(2, 640, 240, scale=2.0)
    taller = drive(3, 320, 160)  # another aspect: its grey frame has another shape
    frames = (small[0], small[1], large[0], large[1], *taller)
    answers = [process_frame(engine, stream, rgb) for rgb in frames]
    assert [a.motion for a in answers] == [False, True, True, True, False, True, True]
    assert all(a.mount is not None for a in answers)
