"""Plain helpers of the service tests (importable by later tests): a reference stepper, a gated
engine, line assertions, frame makers, a real uvicorn on loopback, and a websocket streaming client.
"""

from __future__ import annotations

import asyncio
import json
import socket
import threading
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
import pytest
import service_models

from horizon.geometry import Horizon, ImageFit
from horizon.model_metadata import METADATA_KEY, ModelMetadata
from service.engine import Engine, StepResult, UInt8Image
from service.framing import fit_pixels
from service.settings import Settings


class Reference:
    """The model stepped by hand with onnxruntime, state fed back.

    Independent of the service's streams, batching and line mapping; the fitted pixels come from
    :func:`service.framing.fit_pixels` (the service's single-resample fit of a decoded frame, whose
    own tests compare it with :func:`horizon.imaging.apply_fit` and check its geometry).
    """

    def __init__(self, path: Path) -> None:
        self.session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        props = self.session.get_modelmeta().custom_metadata_map
        self.meta = ModelMetadata.from_json(props[METADATA_KEY])
        self.reset()

    def reset(self) -> None:
        self.state = [np.zeros((1, *s.shape), dtype=np.float32) for s in self.meta.states]

    def step(self, rgb: np.ndarray) -> Horizon:
        height, width = rgb.shape[:2]
        meta = self.meta
        fit = ImageFit.create(meta.fit, width, height, meta.input_width, meta.input_height)
        feeds: dict[str, Any] = {"image": fit_pixels(rgb, fit, meta.pad_value)[None]}
        for spec, value in zip(meta.states, self.state, strict=True):
            feeds[spec.input] = value
        names = ["omega", "theta", *(s.output for s in meta.states)]
        omega, theta, *state = self.session.run(names, feeds)
        self.state = list(state)
        net = Horizon.from_normalized(
            float(omega.reshape(-1)[0]),
            float(theta.reshape(-1)[0]),
            meta.input_width,
            meta.input_height,
        )
        return fit.inverse(net)


def batch_tolerance_px(width: float, height: float, eps: float = 1e-6) -> float:
    """``eps`` in the model's normalised outputs, in border-point pixels.

    A frame micro-batched with other streams' frames may differ from a batch-1 step by about one
    float32 ulp (float32 reductions are ordered differently in a batch).
    """
    return eps * (height + width / 2)


def assert_line(message_h: dict[str, Any], expected: Horizon, tol: float = 1e-6) -> None:
    """A message's ``H`` against a line (border points, pixels)."""
    assert message_h["left"][0] == 0.0
    assert message_h["right"][0] == pytest.approx(expected.width)
    assert message_h["left"][1] == pytest.approx(expected.y_left, abs=tol)
    assert message_h["right"][1] == pytest.approx(expected.y_right, abs=tol)


class GatedEngine(Engine):
    """An engine whose calls wait for ``gate`` (tests hold the model to build up a backlog)."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.gate = threading.Event()
        self.entered = threading.Event()
        self.calls = 0

    def run(self, images: Any, states: Any) -> list[StepResult]:
        self.calls += 1
        self.entered.set()
        if not self.gate.wait(10):
            raise TimeoutError("test gate never opened")
        return super().run(images, states)


@contextmanager
def running_server(
    app: Any, settings: Settings, timeout_s: float = 20.0
) -> Iterator[tuple[str, Any]]:
    """Serve ``app`` with the service's uvicorn server on a free loopback port, in a thread.

    Yields ``(base_url, server)`` with ``base_url`` like ``http://127.0.0.1:PORT``; stops it after.
    """
    from service.cli import DrainingServer, uvicorn_config

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    config = uvicorn_config(app, settings, host="127.0.0.1", port=port, log_level="warning")
    server = DrainingServer(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout_s
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}", server
    finally:
        server.should_exit = True
        thread.join(timeout_s)
        sock.close()


def ws_url(base_url: str) -> str:
    """The websocket stream URL of a server at ``base_url`` (``http://127.0.0.1:PORT``)."""
    return base_url.replace("http://", "ws://") + "/v1/stream"


def wait_detached(registry: Any, stream_id: str, timeout_s: float = 5.0) -> None:
    """Block until the service's stream registry holds ``stream_id`` as detached (resumable)."""
    deadline = time.monotonic() + timeout_s
    while stream_id not in registry.detached:
        assert time.monotonic() < deadline, f"stream {stream_id} was not detached"
        time.sleep(0.01)


async def stream_images(
    ws_url: str,
    images: Iterable[bytes],
    start: dict[str, Any] | None = None,
    timeout_s: float = 60.0,
    headers: dict[str, str] | None = None,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Send encoded images over one ``/v1/stream`` connection (paced: one answer per frame).

    Returns the ``started`` message and every ``horizon``/``dropped``/``error`` message in order;
    ends with ``stop``. A later test streams real KITTI frames with this and compares the
    horizons with ``horizon evaluate`` on the same frames.
    """
    from websockets.asyncio.client import connect

    async with asyncio.timeout(timeout_s):
        async with connect(ws_url, max_size=None, additional_headers=headers) as ws:
            await ws.send(json.dumps({"type": "start", **(start or {})}))
            started = json.loads(await ws.recv())
            answers: list[dict[str, Any]] = []
            for index, data in enumerate(images):
                await ws.send(json.dumps({"type": "meta", "seq": index}))
                await ws.send(data)
                answers.append(json.loads(await ws.recv()))
            await ws.send(json.dumps({"type": "stop"}))
            async for text in ws:
                message = json.loads(text)
                if message["type"] == "stopped":
                    break
                answers.append(message)
    return started, answers


def stream_files(ws_url: str, paths: Iterable[Path], **kwargs: Any) -> list[dict[str, Any]]:
    """Synchronous :func:`stream_images` over image files; returns the ``horizon`` messages."""
    _, answers = asyncio.run(stream_images(ws_url, (Path(p).read_bytes() for p in paths), **kwargs))
    return [a for a in answers if a["type"] == "horizon"]


def make_settings(model: Path, **overrides: Any) -> Settings:
    """Settings for a test (plain-text logs)."""
    return Settings(model=model, log_json=False, **overrides)


def png_frames(
    count: int, width: int, height: int, seed: int = 0
) -> tuple[list[UInt8Image], list[bytes]]:
    """Random smooth RGB frames and their PNG encodings."""
    frames = service_models.random_frames(count, width, height, seed)
    return frames, [service_models.encode(f) for f in frames]
