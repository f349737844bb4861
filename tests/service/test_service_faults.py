"""Faults on a real ``horizon serve`` over loopback: clients that vanish, never read or flood, a
stderr nobody reads, and SIGTERM with frames in flight.

Every test checks behaviour (answers, close codes, counters, memory), never timing.
"""

from __future__ import annotations

import asyncio
import fcntl
import json
import signal
import subprocess
import termios
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from raw_websocket import RawWebsocket
from service_harness import png_frames
from service_models import encode, random_frames

from service.process import ServiceProcess

pytestmark = pytest.mark.slow


def _metric(service: ServiceProcess, name: str) -> float:
    for line in service.metrics_text().splitlines():
        if line.startswith(name + " ") or line.startswith(name + "{"):
            return float(line.rsplit(" ", 1)[1])
    raise KeyError(name)


def _rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise KeyError("VmRSS")


async def _stream(url: str, frames: list[bytes], policy: str = "none") -> list[dict[str, Any]]:
    """Stream frames paced (one answer per frame), then stop; returns every answer."""
    from websockets.asyncio.client import connect

    answers: list[dict[str, Any]] = []
    async with asyncio.timeout(120), connect(url, max_size=None) as ws:
        await ws.send(json.dumps({"type": "start", "drop_policy": policy}))
        assert json.loads(await ws.recv())["type"] == "started"
        for data in frames:
            await ws.send(data)
            answers.append(json.loads(await ws.recv()))
        await ws.send(json.dumps({"type": "stop"}))
        async for text in ws:
            if json.loads(text)["type"] == "stopped":
                break
    return answers


def _assert_no_tracebacks(service: ServiceProcess) -> None:
    log = service.log_text()
    assert "Traceback" not in log, log[-3000:]


@pytest.fixture
def service(toy_models: dict[str, Path]) -> Iterator[ServiceProcess]:
    with ServiceProcess(toy_models["temporal"], {"HORIZON_LOG_LEVEL": "info"}) as running:
        yield running


def test_a_client_vanishing_mid_frame_leaves_a_resumable_stream(service: ServiceProcess) -> None:
    _, encoded = png_frames(3, 320, 240, seed=60)
    with RawWebsocket(service.port) as raw:
        raw.send_text({"type": "start"})
        started = raw.receive_text()
        assert started["type"] == "started"
        raw.send_binary(encoded[0])
        assert raw.receive_text()["type"] == "horizon"
        raw.send_partial_binary(encoded[1], 0.5)
        raw.vanish()
    deadline = time.monotonic() + 30
    while _metric(service, "horizon_resumable_streams") < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _metric(service, "horizon_resumable_streams") == 1
    assert _metric(service, "horizon_active_streams") == 0
    # The server goes on, and the vanished stream resumes where it was.
    answers = asyncio.run(_stream(service.ws_url, encoded[2:]))
    assert [a["type"] for a in answers] == ["horizon"]

    async def resume() -> dict[str, Any]:
        from websockets.asyncio.client import connect

        async with connect(service.ws_url, max_size=None) as ws:
            await ws.send(
                json.dumps(
                    {
                        "type": "start",
                        "stream_id": started["stream_id"],
                        "resume_token": started["resume_token"],
                    }
                )
            )
            message: dict[str, Any] = json.loads(await ws.recv())
            return message

    resumed = asyncio.run(resume())
    assert resumed["resumed"] is True and resumed["next_frame"] == 1
    _assert_no_tracebacks(service)


def test_a_client_that_never_reads_is_bounded_and_others_are_served(
    service: ServiceProcess,
) -> None:
    assert service.process is not None
    frames = [encode(f, ".jpg") for f in random_frames(4, 1242, 375, seed=61)]
    pid = service.process.pid
    asyncio.run(_stream(service.ws_url, frames))  # warm up, then measure memory
    rss_before = _rss_mib(pid)
    hog = RawWebsocket(service.port, receive_buffer=4096)
    hog.send_text({"type": "start", "drop_policy": "latest"})
    hog.sock.settimeout(2.0)
    _, tiny = png_frames(1, 64, 48, seed=65)
    tag = "x" * 60_000  # echoed in every answer: the answers fill the socket buffers quickly
    sent = {"frames": 0, "blocked": False}

    def flood() -> None:
        try:
            for _ in range(5000):
                hog.send_text({"type": "meta", "seq": tag})
                hog.send_binary(tiny[0])
                sent["frames"] += 1
        except OSError:  # a send blocked for 2 s: the server stopped reading, as it should
            sent["blocked"] = True

    flooding = threading.Thread(target=flood, daemon=True)
    flooding.start()
    flooding.join(90)
    try:
        # The server stopped reading the hog once its answers could not be delivered ...
        assert sent["blocked"], sent
        # ... while a well-behaved stream gets every frame answered.
        answers = asyncio.run(_stream(service.ws_url, frames * 5))
        assert [a["type"] for a in answers] == ["horizon"] * 20
        growth = _rss_mib(pid) - rss_before
        assert growth < 150, f"the server grew by {growth:.0f} MiB"
    finally:
        hog.vanish()
    _assert_no_tracebacks(service)


def test_sigterm_answers_every_received_frame_then_closes_1001(
    toy_models: dict[str, Path],
) -> None:
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    # Large PNGs decode slowly enough that frames are still in flight when SIGTERM arrives.
    frames = [encode(f) for f in random_frames(3, 1920, 1080, seed=62)]
    env = {"HORIZON_LOG_LEVEL": "info", "HORIZON_MAX_IN_FLIGHT": "6"}
    with ServiceProcess(toy_models["temporal"], env) as service:
        assert service.process is not None

        async def run() -> tuple[list[dict[str, Any]], int | None]:
            answers: list[dict[str, Any]] = []
            code = None
            async with asyncio.timeout(60), connect(service.ws_url, max_size=None) as ws:
                await ws.send(json.dumps({"type": "start", "drop_policy": "none"}))
                await ws.recv()
                for index in range(24):
                    await ws.send(frames[index % 3])
                assert service.process is not None
                service.process.send_signal(signal.SIGTERM)
                try:
                    async for text in ws:
                        answers.append(json.loads(text))
                except ConnectionClosed:
                    pass
                code = ws.close_code
            return answers, code

        answers, code = asyncio.run(run())
        # uvicorn re-raises the signal after its graceful shutdown.
        assert service.process.wait(30) in (0, -signal.SIGTERM)
        log = service.log_text()
    assert code == 1001
    assert answers, "no frame was answered before the close"
    assert [a["type"] for a in answers] == ["horizon"] * len(answers)
    assert [a["frame"] for a in answers] == list(range(len(answers)))
    closed = [json.loads(line) for line in log.splitlines() if '"stream_closed"' in line]
    assert len(closed) == 1 and closed[0]["outcome"] == "drain"
    # Every frame the server received was answered.
    assert closed[0]["frames"] == closed[0]["processed"] == len(answers)


def test_a_connect_disconnect_flood_keeps_resumable_streams_bounded(
    toy_models: dict[str, Path],
) -> None:
    env = {"HORIZON_MAX_STREAMS": "4", "HORIZON_LOG_LEVEL": "warning"}
    _, encoded = png_frames(1, 160, 120, seed=63)
    with ServiceProcess(toy_models["temporal"], env) as service:
        for index in range(60):
            with RawWebsocket(service.port) as raw:
                raw.send_text({"type": "start"})
                raw.receive_text()
                if index % 2:
                    raw.send_binary(encoded[0])
                if index % 3:
                    raw.vanish()
        deadline = time.monotonic() + 30
        while _metric(service, "horizon_active_streams") > 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _metric(service, "horizon_active_streams") == 0
        assert _metric(service, "horizon_resumable_streams") <= 4 * 4
        answers = asyncio.run(_stream(service.ws_url, encoded))
        assert [a["type"] for a in answers] == ["horizon"]
        _assert_no_tracebacks(service)


def test_logging_never_blocks_when_nobody_reads_stderr(toy_models: dict[str, Path]) -> None:
    """stderr is a pipe never read: once it is full, the service must still answer."""
    port_probe = ServiceProcess(toy_models["temporal"])
    env = {**port_probe.environment, "HORIZON_LOG_LEVEL": "info", "HORIZON_LOG_JSON": "true"}
    process = subprocess.Popen(
        port_probe.command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    assert process.stderr is not None
    try:
        deadline = time.monotonic() + 90
        while not port_probe._ready():
            assert process.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        # Each bad frame logs a line (~250 bytes): far more than a pipe holds (64 KiB here). The
        # corrupt PNGs pass the header check and make libpng itself write to fd 2 while decoding.
        corrupt = bytearray(encode(random_frames(1, 64, 48, seed=66)[0]))
        corrupt[60:80] = b"\xff" * 20
        for _ in range(25):
            with RawWebsocket(port_probe.port) as raw:
                raw.send_text({"type": "start"})
                raw.receive_text()
                for index in range(20):
                    raw.send_binary(bytes(corrupt) if index % 2 else b"not an image " * 20)
                    assert raw.receive_text()["code"] == "bad_image"
        queued = fcntl.ioctl(process.stderr.fileno(), termios.FIONREAD, b"\0\0\0\0")
        assert int.from_bytes(queued, "little") >= 60_000, "stderr's pipe should be full"
        _, encoded = png_frames(5, 320, 240, seed=64)
        answers = asyncio.run(_stream(port_probe.ws_url, encoded))
        assert [a["type"] for a in answers] == ["horizon"] * 5
        with urllib.request.urlopen(port_probe.http_url + "/healthz", timeout=10) as response:
            assert response.status == 200
        process.send_signal(signal.SIGTERM)
        # A writer stuck on the pipe does not hold up the exit (uvicorn re-raises the signal).
        assert process.wait(30) in (0, -signal.SIGTERM)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        process.stderr.close()
