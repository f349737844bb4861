"""Calibration in the service: the stream's mount estimate, driven without sockets and over a real
uvicorn on loopback (the ``calibrated`` line and ``mount`` of every answer, the start/config
option, reset, resume, REST without a mount, bad frames that leave it alone)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import httpx
import pytest
from service_harness import (
    make_settings,
    png_frames,
    running_server,
    stream_images,
    wait_detached,
    ws_url,
)
from websockets.asyncio.client import connect

from horizon.calibration import (
    CalibrationParams,
    CalibrationState,
    MountPrior,
    calibrated_line,
    step,
)
from horizon.geometry import Intrinsics, Pose, up_from_horizon
from service.app import create_app
from service.engine import Engine
from service.stream import StreamState, process_frame


def test_the_stream_feeds_the_raw_line_to_the_estimator(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal"])
    stream = StreamState(
        "s", "t", engine.zero_state(), calibration=CalibrationParams(), edges=False
    )  # with edges on, the turned line (test_service_edges.py)
    frames, _ = png_frames(5, 320, 240, seed=40)
    state = CalibrationState.start()
    k = Intrinsics.default_for(320, 240)
    for rgb in frames:
        estimate = process_frame(engine, stream, rgb)
        measured = Pose.from_up(up_from_horizon(estimate.raw, k))
        state, pose = step(state, measured.roll_deg, measured.pitch_deg)
        assert estimate.mount == pose
        assert estimate.calibrated == calibrated_line(pose, k, 320, 240)
    assert stream.calibration == state
    stream.reset()
    assert stream.calibration == CalibrationState.start()


def test_configure_calibration(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal"])
    stream = StreamState("s", "t", engine.zero_state(), calibration=CalibrationParams())
    frames, _ = png_frames(3, 160, 120, seed=41)
    for rgb in frames:
        process_frame(engine, stream, rgb)
    learnt = stream.calibration
    assert learnt is not None and learnt.frames == 3
    stream.configure_calibration(time_constant_frames=200.0)  # keeps what it learnt
    assert stream.calibration is not None and stream.calibration.frames == 3
    assert stream.calibration.params.time_constant_frames == 200.0
    stream.configure_calibration(mount=MountPrior(1.0, -2.0, 0.4))  # starts from a known mount
    assert stream.calibration.frames == 0 and stream.calibration.roll.mount == 1.0
    stream.reset()
    assert stream.calibration.pitch.mount == -2.0  # reset returns to that start point
    stream.configure_calibration(enabled=False)
    assert stream.calibration is None
    assert process_frame(engine, stream, frames[0]).mount is None
    stream.configure_calibration(time_constant_frames=30.0)  # off stays off
    assert stream.calibration is None
    stream.configure_calibration(enabled=True, time_constant_frames=30.0)
    assert stream.calibration == CalibrationState.start(
        CalibrationParams(time_constant_frames=30.0)
    )


def test_calibration_over_real_sockets(toy_models: dict[str, Path]) -> None:
    settings = make_settings(toy_models["temporal"])
    frames, encoded = png_frames(4, 320, 240, seed=42)

    async def drive(url: str) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        async with connect(url, max_size=None) as ws:
            await ws.send(json.dumps({"type": "start"}))
            assert json.loads(await ws.recv())["type"] == "started"
            for data in encoded[:2]:
                await ws.send(data)
                out.append(json.loads(await ws.recv()))
            await ws.send(b"not an image")  # a bad frame: an error, the mount untouched
            out.append(json.loads(await ws.recv()))
            await ws.send(encoded[2])
            out.append(json.loads(await ws.recv()))
            await ws.send(
                json.dumps(
                    {
                        "type": "config",
                        "calibration": {
                            "time_constant_frames": 80,
                            "mount": {"roll_deg": 1.5, "pitch_deg": -2.0, "sd_deg": 0.2},
                        },
                    }
                )
            )
            out.append(json.loads(await ws.recv()))
            await ws.send(encoded[3])
            out.append(json.loads(await ws.recv()))
            await ws.send(json.dumps({"type": "config", "calibration": {"enabled": False}}))
            out.append(json.loads(await ws.recv()))
            await ws.send(encoded[3])
            out.append(json.loads(await ws.recv()))
        return out

    with running_server(create_app(settings), settings) as (base, _):
        answers = asyncio.run(asyncio.wait_for(drive(ws_url(base)), 30))
        _, off = asyncio.run(
            stream_images(ws_url(base), encoded[:1], start={"calibration": {"enabled": False}})
        )
        rest = httpx.post(
            base + "/v1/horizon",
            content=encoded[0],
            headers={"Content-Type": "image/png"},
            timeout=10,
        ).json()
    first, second, bad, third, configured, fourth, configured_off, plain = answers
    assert set(first["calibrated"]) == set(first["horizon"])  # a line in the same form
    assert set(first["mount"]) == {
        "roll_deg",
        "pitch_deg",
        "roll_sd_deg",
        "pitch_sd_deg",
        "frames",
        "status",
    }
    assert first["mount"]["frames"] == 1 and first["mount"]["status"] == "calibrating"
    assert bad["type"] == "error" and bad["frame"] == 2
    assert second["mount"]["frames"] == 2 and third["mount"]["frames"] == 3
    # The same frames without the bad one, offline: the bad frame changed nothing.
    engine = Engine(toy_models["temporal"])
    stream = StreamState("s", "t", engine.zero_state(), calibration=CalibrationParams())
    expected = [process_frame(engine, stream, rgb).mount for rgb in frames[:3]]
    assert expected[2] is not None
    assert third["mount"]["roll_deg"] == pytest.approx(expected[2].mount_roll_deg, abs=1e-9)
    assert configured["calibration"] == {
        "enabled": True,
        "time_constant_frames": 80.0,
        "edges": True,
        "motion": True,
    }
    assert fourth["mount"]["frames"] == 1
    assert abs(fourth["mount"]["roll_deg"] - 1.5) < 1.0  # a confident start moves little
    assert configured_off["calibration"] == {"enabled": False}
    assert "calibrated" not in plain and "mount" not in plain
    assert "calibrated" not in off[0] and "mount" not in off[0]
    assert "horizon" in rest and "mount" not in rest and "calibrated" not in rest


def test_calibration_off_by_setting_and_on_by_the_stream(toy_models: dict[str, Path]) -> None:
    settings = make_settings(
        toy_models["temporal"], calibration=False, calibration_time_constant_frames=60
    )
    _, encoded = png_frames(1, 160, 120, seed=44)
    with running_server(create_app(settings), settings) as (base, _):
        _, off = asyncio.run(stream_images(ws_url(base), encoded))
        _, on = asyncio.run(
            stream_images(ws_url(base), encoded, start={"calibration": {"enabled": True}})
        )
    assert "mount" not in off[0]
    assert on[0]["mount"]["frames"] == 1


def test_a_resumed_stream_keeps_its_mount(toy_models: dict[str, Path]) -> None:
    settings = make_settings(toy_models["temporal"])
    _, encoded = png_frames(4, 160, 120, seed=43)

    async def first_part(url: str) -> dict[str, Any]:
        async with connect(url) as ws:
            await ws.send(json.dumps({"type": "start"}))
            started = json.loads(await ws.recv())
            for data in encoded[:2]:
                await ws.send(data)
                await ws.recv()
        return dict(started)

    with running_server(create_app(settings), settings) as (base, server):
        url = ws_url(base)
        started = asyncio.run(first_part(url))
        wait_detached(server.config.app.state.context.registry, started["stream_id"])
        _, answers = asyncio.run(
            stream_images(
                url,
                encoded[2:],
                start={"stream_id": started["stream_id"], "resume_token": started["resume_token"]},
            )
        )
    assert [a["mount"]["frames"] for a in answers] == [3, 4]
