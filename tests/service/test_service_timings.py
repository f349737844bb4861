"""A frame's ``timings_ms`` are consecutive parts of its ``latency_ms``: they add up to it."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from fastapi.testclient import TestClient
from service_harness import png_frames


def test_timings_add_up_to_the_latency(client_factory: Callable[..., TestClient]) -> None:
    client = client_factory()
    _, encoded = png_frames(4, 640, 360, seed=70)
    with client.websocket_connect("/v1/stream") as ws:
        ws.send_json({"type": "start"})
        ws.receive_json()
        for data in encoded:
            ws.send_bytes(data)
            answer = ws.receive_json()
            parts = answer["timings_ms"]
            assert set(parts) == {"queued", "decode", "model", "answer"}
            assert all(value >= 0 for value in parts.values())
            assert sum(parts.values()) == pytest.approx(answer["latency_ms"], rel=1e-9, abs=1e-9)
