"""Edges in the service (``calibration.edges``): the stream feeds its mount estimator the raw line
turned by the frame's near-vertical edges, found on the decode pool in the sent image's pixels
(also from a reduced JPEG decode); the raw and smoothed lines stay the network's; answers carry
``edges``; ``config`` turns it off and on, and a setting turns it off for every stream."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from service_harness import make_settings, running_server, stream_images, ws_url
from service_models import encode, vertical_scene
from websockets.asyncio.client import connect

from horizon.calibration import CalibrationParams, CalibrationState, step
from horizon.edges import find_segments, refine, residual_roll
from horizon.geometry import Intrinsics, Pose, up_from_horizon
from service.app import create_app
from service.engine import Engine
from service.framing import edge_reduction
from service.images import ImageHeader
from service.stream import StreamState, process_frame

TRUE = Pose(4.0, 1.0)
K = Intrinsics(300.0, 300.0, 330.0, 110.0)  # test_edges.scene's camera, 640x240


def drawn_frames(count: int, scale: int = 1) -> list[np.ndarray]:
    k = Intrinsics(
        K.fx * scale, K.fy * scale, (K.cx + 0.5) * scale - 0.5, (K.cy + 0.5) * scale - 0.5
    )
    return [
        vertical_scene(TRUE.up(), k.matrix(), 640 * scale, 240 * scale, seed=s)
        for s in range(count)
    ]


def test_the_stream_feeds_the_edge_turned_line(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal"])
    frames = drawn_frames(5)
    with_edges = StreamState(
        "s", "t", engine.zero_state(), intrinsics=K, calibration=CalibrationParams()
    )
    without = StreamState(
        "s", "t", engine.zero_state(), intrinsics=K, calibration=CalibrationParams(), edges=False
    )
    state = CalibrationState.start()
    for rgb in frames:
        estimate = process_frame(engine, with_edges, rgb)
        plain = process_frame(engine, without, rgb)
        assert estimate.raw == plain.raw and estimate.smoothed == plain.smoothed
        turn = refine(estimate.raw, K, find_segments(rgb))
        assert estimate.edges == turn.segments and turn.segments >= 5
        measured = Pose.from_up(up_from_horizon(turn.horizon, K))
        state, pose = step(state, measured.roll_deg, measured.pitch_deg)
        assert estimate.mount == pose
        assert plain.edges is None
    assert with_edges.calibration == state
    # The toy network does not see the 4-degree roll; the edges do.
    assert estimate.mount is not None and plain.mount is not None
    assert abs(estimate.mount.roll_deg - TRUE.roll_deg) < 0.5
    assert abs(plain.mount.roll_deg - TRUE.roll_deg) > 2.0


def test_frames_without_edges_feed_the_raw_line(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal"])
    stream = StreamState("s", "t", engine.zero_state(), calibration=CalibrationParams())
    blank = np.full((240, 320, 3), 90, np.uint8)
    estimate = process_frame(engine, stream, blank)
    measured = Pose.from_up(up_from_horizon(estimate.raw, Intrinsics.default_for(320, 240)))
    _, pose = step(CalibrationState.start(), measured.roll_deg, measured.pitch_deg)
    assert estimate.edges == 0 and estimate.mount == pose


def test_a_reduced_jpeg_decode_gives_segments_in_the_sent_pixels(
    toy_models: dict[str, Path],
) -> None:
    engine = Engine(toy_models["temporal"])
    (rgb,) = drawn_frames(1, scale=4)  # 2560x960: the toy input would allow a reduction of 8
    data = encode(rgb, ".jpg", quality=95)
    header = ImageHeader("jpeg", 2560, 960)
    prepared = engine.prepare_encoded(data, header, reduce=True, edges=True)
    assert prepared.reduction == 4  # 640 wide: the detector's width, not 320
    segments = prepared.find_segments()
    assert segments is not None and segments.a.max() > 1280
    k4 = Intrinsics(K.fx * 4, K.fy * 4, (K.cx + 0.5) * 4 - 0.5, (K.cy + 0.5) * 4 - 0.5)
    found = residual_roll(segments, TRUE.up(), k4.matrix())
    assert found is not None and abs(found[0]) < 0.3
    assert engine.prepare_encoded(data, header, reduce=True).find_segments() is None
    assert engine.prepare_encoded(data, header, reduce=True).reduction == 8
    # KITTI's 1242 decodes at 621 (>= 90 % of 640), 1080p at 960, a small frame whole
    assert [edge_reduction(w) for w in (1242, 1920, 2560, 500)] == [2, 2, 4, 1]


def test_a_sent_png_gives_the_segments_of_the_decoded_frame(toy_models: dict[str, Path]) -> None:
    # The session finds an encoded frame's segments while the model steps; process_frame finds
    # those of a decoded one: a lossless frame gives both paths the same segments.
    engine = Engine(toy_models["temporal"])
    (rgb,) = drawn_frames(1, scale=2)  # 1280x480
    sent = engine.prepare_encoded(encode(rgb), ImageHeader("png", 1280, 480), edges=True)
    decoded = engine.prepare(rgb, edges=True)
    found, expected = sent.find_segments(), decoded.find_segments()
    assert found is not None and expected is not None and len(found) == len(expected) >= 5
    np.testing.assert_array_equal(found.a, expected.a)
    np.testing.assert_array_equal(found.b, expected.b)
    np.testing.assert_array_equal(found.a, find_segments(rgb).a)


def test_edges_over_real_sockets(toy_models: dict[str, Path]) -> None:
    settings = make_settings(toy_models["temporal"])
    encoded = [encode(f) for f in drawn_frames(3)]

    async def drive(url: str) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        async with connect(url, max_size=None) as ws:
            await ws.send(json.dumps({"type": "start"}))
            assert json.loads(await ws.recv())["type"] == "started"
            await ws.send(encoded[0])
            out.append(json.loads(await ws.recv()))
            await ws.send(b"\x89PNG but not one")  # a bad frame: an error, nothing learnt
            out.append(json.loads(await ws.recv()))
            await ws.send(json.dumps({"type": "config", "calibration": {"edges": False}}))
            out.append(json.loads(await ws.recv()))
            await ws.send(encoded[1])
            out.append(json.loads(await ws.recv()))
            await ws.send(json.dumps({"type": "config", "calibration": {"edges": True}}))
            out.append(json.loads(await ws.recv()))
            await ws.send(encoded[2])
            out.append(json.loads(await ws.recv()))
        return out

    with running_server(create_app(settings), settings) as (base, _):
        first, bad, off, plain, on, turned = asyncio.run(asyncio.wait_for(drive(ws_url(base)), 30))
    assert first["edges"] >= 5 and first["mount"]["frames"] == 1
    assert bad["type"] == "error"
    assert off["calibration"]["edges"] is False and on["calibration"]["edges"] is True
    assert "edges" not in plain and plain["mount"]["frames"] == 2
    assert turned["edges"] >= 5 and turned["mount"]["frames"] == 3

    # A setting turns edges off for every stream; a stream may turn them on.
    settings = make_settings(toy_models["temporal"], calibration_edges=False)
    with running_server(create_app(settings), settings) as (base, _):
        _, answers = asyncio.run(stream_images(ws_url(base), encoded[:1]))
        _, opted = asyncio.run(
            stream_images(ws_url(base), encoded[:1], start={"calibration": {"edges": True}})
        )
    assert "edges" not in answers[0] and "mount" in answers[0]
    assert opted[0]["edges"] >= 5


@pytest.mark.parametrize("edges", [True, False])
def test_calibration_off_means_no_edges(toy_models: dict[str, Path], edges: bool) -> None:
    engine = Engine(toy_models["temporal"])
    stream = StreamState("s", "t", engine.zero_state(), calibration=None, edges=edges)
    assert not stream.uses_edges
    estimate = process_frame(engine, stream, drawn_frames(1)[0])
    assert estimate.edges is None and estimate.mount is None
