"""``horizon serve`` as users run it: settings from flags and environment, JSON logs, SIGTERM drain."""

from __future__ import annotations

import asyncio
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from service_harness import png_frames
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from service.cli import main
from service.logs import JsonFormatter, RedactTokens, log_event
from service.settings import Settings

REPO = Path(__file__).resolve().parents[2]


def test_settings_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HORIZON_API_KEYS", "a, b,,c")
    monkeypatch.setenv("HORIZON_MAX_STREAMS", "3")
    monkeypatch.setenv("HORIZON_MICRO_BATCHING", "true")
    monkeypatch.setenv("HORIZON_DROP_POLICY", "none")
    settings = Settings()
    assert settings.api_keys == ["a", "b", "c"]
    assert (settings.max_streams, settings.micro_batching, settings.drop_policy) == (
        3,
        True,  # the default is off
        "none",
    )
    assert Settings(max_streams=5).max_streams == 5  # arguments beat the environment
    defaults = Settings.model_fields
    assert defaults["resume_ttl_s"].default == 30.0
    assert defaults["max_in_flight"].default == 2
    assert defaults["smoothing"].default == 0.5
    assert defaults["max_message_bytes"].default == 8 * 1024 * 1024


def test_missing_model_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--model", str(tmp_path / "nope.onnx")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_tokens_never_reach_the_log() -> None:
    record = logging.LogRecord(
        "uvicorn.error",
        logging.INFO,
        __file__,
        1,
        '%s - "WebSocket %s" [accepted]',
        ("127.0.0.1:5", "/v1/stream?x=1&token=s3cret"),
        None,
    )
    RedactTokens().filter(record)
    assert "s3cret" not in record.getMessage() and "token=***" in record.getMessage()
    logger = logging.getLogger("service.test")
    captured: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            captured.append(JsonFormatter().format(record))

    handler = Keep()
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        log_event(logger, "stream_open", stream_id="abc", resumed=False)
    finally:
        logger.removeHandler(handler)
    line = json.loads(captured[0])
    assert (line["event"], line["stream_id"], line["level"]) == ("stream_open", "abc", "info")


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_horizon_serve_process_drains_on_sigterm(toy_models: dict[str, Path]) -> None:
    port = _free_port()
    env = {**os.environ, "HORIZON_API_KEYS": "s3cret", "HORIZON_SHUTDOWN_GRACE_S": "5"}
    command = [
        sys.executable,
        "-m",
        "horizon.cli",
        "serve",
        "--model",
        str(toy_models["temporal"]),
        "--port",
        str(port),
    ]
    process = subprocess.Popen(
        command, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    base = f"http://127.0.0.1:{port}"
    _, encoded = png_frames(1, 320, 240)

    async def stream_then_terminate() -> tuple[str, int | None]:
        async with connect(f"ws://127.0.0.1:{port}/v1/stream?token=s3cret") as ws:
            await ws.send(encoded[0])
            assert json.loads(await ws.recv())["type"] == "started"
            kind = json.loads(await ws.recv())["type"]
            process.send_signal(signal.SIGTERM)
            with pytest.raises(ConnectionClosed) as info:
                await asyncio.wait_for(ws.recv(), 10)
            return kind, info.value.rcvd.code if info.value.rcvd else None

    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                if httpx.get(base + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert process.poll() is None, process.communicate()[1]
            assert time.monotonic() < deadline, "horizon serve did not start"
            time.sleep(0.1)
        assert httpx.get(base + "/v1/models", timeout=5).status_code == 401
        kind, code = asyncio.run(stream_then_terminate())
        _, stderr = process.communicate(timeout=20)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert (kind, code) == ("horizon", 1001)
    assert process.returncode in (0, -signal.SIGTERM)  # uvicorn re-raises the signal it caught
    assert "s3cret" not in stderr
    events = [json.loads(line) for line in stderr.splitlines() if line.startswith("{")]
    opened = [e for e in events if e.get("event") == "stream_open"]
    assert opened and opened[0]["stream_id"]
    closed = [e for e in events if e.get("event") == "stream_closed"]
    assert closed and closed[0]["outcome"] == "drain"
