"""A real uvicorn on loopback driven by the ``websockets`` client; the process never imports torch."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import httpx
import pytest
from service_harness import (
    GatedEngine,
    Reference,
    assert_line,
    batch_tolerance_px,
    make_settings,
    png_frames,
    running_server,
    stream_images,
    wait_detached,
    ws_url,
)
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from service.app import create_app

REPO = Path(__file__).resolve().parents[2]


def test_interleaved_streams_over_real_sockets(toy_models: dict[str, Path]) -> None:
    settings = make_settings(toy_models["temporal"])
    frames_a, encoded_a = png_frames(4, 1242, 375, seed=30)
    frames_b, encoded_b = png_frames(4, 640, 480, seed=31)

    async def drive(url: str) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        async with connect(url, max_size=None) as a, connect(url, max_size=None) as b:
            await a.send(json.dumps({"type": "start", "smoothing": 1.0}))
            await b.send(json.dumps({"type": "start"}))
            assert json.loads(await a.recv())["type"] == "started"
            assert json.loads(await b.recv())["type"] == "started"
            out_a, out_b = [], []
            for i in range(4):
                await a.send(encoded_a[i])
                await b.send(encoded_b[i])
                out_b.append(json.loads(await b.recv()))
                out_a.append(json.loads(await a.recv()))
            return out_a, out_b

    with running_server(create_app(settings), settings) as (base, _):
        out_a, out_b = asyncio.run(asyncio.wait_for(drive(ws_url(base)), 30))
        assert httpx.get(base + "/healthz", timeout=5).json() == {"status": "ok"}
    ref_a, ref_b = Reference(toy_models["temporal"]), Reference(toy_models["temporal"])
    for i in range(4):
        assert out_a[i]["frame"] == out_b[i]["frame"] == i
        # the two streams' frames may share a micro-batch
        assert_line(out_a[i]["horizon"], ref_a.step(frames_a[i]), tol=batch_tolerance_px(1242, 375))
        assert_line(out_b[i]["horizon"], ref_b.step(frames_b[i]), tol=batch_tolerance_px(640, 480))


def test_stream_helper_resume_and_auth(toy_models: dict[str, Path]) -> None:
    settings = make_settings(toy_models["temporal"], api_keys="k")
    frames, encoded = png_frames(5, 320, 240, seed=32)
    auth = {"Authorization": "Bearer k"}

    async def first_part(url: str) -> dict[str, Any]:
        async with connect(url + "?token=k") as ws:
            await ws.send(json.dumps({"type": "start", "smoothing": 1.0}))
            started = json.loads(await ws.recv())
            for data in encoded[:2]:
                await ws.send(data)
                assert json.loads(await ws.recv())["type"] == "horizon"
        return dict(started)

    async def refused(url: str) -> int | None:
        async with connect(url) as ws:  # refused right after the handshake
            assert json.loads(await ws.recv())["code"] == "unauthorized"
            with pytest.raises(ConnectionClosed) as info:
                await ws.recv()
            return info.value.rcvd.code if info.value.rcvd else None

    with running_server(create_app(settings), settings) as (base, server):
        url = ws_url(base)
        assert asyncio.run(refused(url)) == 1008
        started = asyncio.run(first_part(url))
        wait_detached(server.config.app.state.context.registry, started["stream_id"])
        resumed, answers = asyncio.run(
            stream_images(
                url,
                encoded[2:],
                start={"stream_id": started["stream_id"], "resume_token": started["resume_token"]},
                headers=auth,
            )
        )
    assert resumed["resumed"] is True
    reference = Reference(toy_models["temporal"])
    expected = [reference.step(f) for f in frames]
    assert [a["frame"] for a in answers] == [2, 3, 4]
    assert [a["seq"] for a in answers] == [0, 1, 2]
    for answer, line in zip(answers, expected[2:], strict=True):
        assert_line(answer["horizon"], line)


def test_graceful_shutdown_answers_received_frames_then_closes_1001(
    toy_models: dict[str, Path],
) -> None:
    engine = GatedEngine(toy_models["temporal"])
    settings = make_settings(toy_models["temporal"], drop_policy="none", max_in_flight=3)
    _, encoded = png_frames(3, 160, 120, seed=33)
    app = create_app(settings, engine=engine)

    async def drive(url: str, server: Any) -> tuple[list[str], int | None]:
        async with connect(url) as ws:
            await ws.send(json.dumps({"type": "start"}))
            json.loads(await ws.recv())
            for data in encoded:
                await ws.send(data)
            await asyncio.to_thread(engine.entered.wait, 5)
            await asyncio.sleep(0.2)  # let the server read all three frames
            server.should_exit = True
            await asyncio.sleep(0.2)
            engine.gate.set()
            types = []
            try:
                while True:
                    types.append(json.loads(await ws.recv())["type"])
            except ConnectionClosed as closed:
                return types, closed.rcvd.code if closed.rcvd else None

    with running_server(app, settings) as (base, server):
        types, code = asyncio.run(asyncio.wait_for(drive(ws_url(base), server), 30))
    assert types == ["horizon", "horizon", "horizon"]
    assert code == 1001


def test_oversized_message_closes_1009(toy_models: dict[str, Path]) -> None:
    settings = make_settings(toy_models["temporal"], max_message_bytes=64 * 1024)

    async def drive(url: str) -> tuple[str, int | None]:
        async with connect(url, max_size=None) as ws:
            await ws.send(json.dumps({"type": "start"}))
            await ws.recv()
            await ws.send(b"\xff\xd8" + b"\0" * (100 * 1024))  # over the limit, under 2x
            code = json.loads(await ws.recv())["code"]
            await ws.send(b"\xff\xd8" + b"\0" * (200 * 1024))  # over 2x: uvicorn closes
            with pytest.raises(ConnectionClosed) as info:
                await ws.recv()
            return code, info.value.rcvd.code if info.value.rcvd else None

    with running_server(create_app(settings), settings) as (base, _):
        assert asyncio.run(asyncio.wait_for(drive(ws_url(base)), 30)) == ("too_large", 1009)


def test_service_never_imports_torch(toy_models: dict[str, Path]) -> None:
    script = textwrap.dedent(
        f"""
        import json, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from fastapi.testclient import TestClient
        from service.app import create_app
        from service.cli import main
        from service.settings import Settings
        from service_harness import png_frames
        app = create_app(Settings(model={str(toy_models["temporal"])!r}))
        _, encoded = png_frames(1, 64, 48)
        with TestClient(app) as client:
            assert client.post("/v1/horizon", content=encoded[0],
                               headers={{"Content-Type": "image/png"}}).status_code == 200
            with client.websocket_connect("/v1/stream") as ws:
                ws.send_bytes(encoded[0]); ws.receive_json(); ws.receive_json()
        banned = ("torch", "horizon.models", "horizon.training", "horizon.data.datasets")
        print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] == "torch" or m in banned)))
        """
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=REPO
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.strip().splitlines()[-1]) == []
