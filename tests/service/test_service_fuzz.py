"""Property-based fuzzing of ``/v1/stream`` and ``POST /v1/horizon`` on a real uvicorn (hypothesis).

Any sequence of messages, any body, any query: the server answers with the protocol's own
messages and codes, never ``internal`` or a 500, logs no exception, and accounts for every frame.
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from service_harness import make_settings, png_frames, running_server
from service_models import encode, random_frames

from service.app import create_app

pytestmark = pytest.mark.slow

_, _PNGS = png_frames(2, 96, 64, seed=80)
_JPEG = encode(random_frames(1, 120, 80, seed=81)[0], ".jpg")
_VALID = [*_PNGS, _JPEG]


class _Errors(logging.Handler):
    """Collects every record at ERROR or above, and any record carrying an exception."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        if record.levelno >= logging.ERROR or record.exc_info:
            self.records.append(record)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, _Errors]]:
    import service_models

    model = service_models.temporal_model(tmp_path_factory.mktemp("fuzz") / "temporal.onnx")
    config = make_settings(model, max_message_bytes=64 * 1024, max_pixels=1 << 20)
    errors = _Errors()
    loggers = [logging.getLogger(name) for name in ("service", "uvicorn", "uvicorn.error")]
    for logger in loggers:
        logger.addHandler(errors)
    try:
        with running_server(create_app(config), config) as (base_url, _):
            yield base_url, errors
    finally:
        for logger in loggers:
            logger.removeHandler(errors)


# -- strategies -------------------------------------------------------------------------------------
def _mutated(data: st.DrawFn) -> bytes:
    image = bytearray(data(st.sampled_from(_VALID)))
    for _ in range(data(st.integers(1, 8))):
        image[data(st.integers(0, min(len(image) - 1, 200)))] = data(st.integers(0, 255))
    return bytes(image[: data(st.integers(1, len(image)))])


@st.composite
def _binary(draw: st.DrawFn) -> bytes:
    kind = draw(st.sampled_from(["valid", "mutated", "random", "empty"]))
    if kind == "valid":
        return draw(st.sampled_from(_VALID))
    if kind == "mutated":
        return _mutated(draw)
    if kind == "random":
        return draw(st.binary(min_size=1, max_size=300))
    return b""


_FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 5))
_JSONISH = st.recursive(
    st.one_of(st.none(), st.booleans(), _FLOATS, st.text(max_size=20)),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=10,
)
_FIELDS = {
    "smoothing": _FLOATS,
    "drop_policy": st.sampled_from(["latest", "none", "oldest", ""]),
    "intrinsics": st.one_of(
        st.none(),
        st.fixed_dictionaries({k: _FLOATS for k in ("fx", "fy", "cx", "cy")}),
        _JSONISH,
    ),
    "seq": _JSONISH,
    "timestamp": _JSONISH,
    "stream_id": st.one_of(st.text(max_size=12), _JSONISH),
    "resume_token": st.one_of(st.text(max_size=12), _JSONISH),
}


@st.composite
def _text(draw: st.DrawFn) -> str:
    kind = draw(st.sampled_from(["message", "message", "garbage", "json"]))
    if kind == "garbage":
        return draw(st.text(max_size=200))
    if kind == "json":
        return json.dumps(draw(_JSONISH))
    message: dict[str, Any] = {
        "type": draw(st.sampled_from(["start", "meta", "reset", "config", "bogus", 3]))
    }
    for name in draw(st.lists(st.sampled_from(sorted(_FIELDS)), max_size=4, unique=True)):
        message[name] = draw(_FIELDS[name])
    return json.dumps(message)


_MESSAGES = st.lists(st.one_of(_binary(), _text()), min_size=1, max_size=10)


# -- the websocket ----------------------------------------------------------------------------------
async def _session(url: str, messages: list[bytes | str]) -> tuple[list[dict[str, Any]], int]:
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    answers: list[dict[str, Any]] = []
    async with asyncio.timeout(30), connect(url, max_size=None) as ws:
        try:
            for message in messages:
                await ws.send(message)
            await ws.send(json.dumps({"type": "stop"}))
            async for text in ws:
                answers.append(json.loads(text))
        except ConnectionClosed:
            pass
        code = ws.close_code
    assert code is not None
    return answers, code


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(messages=_MESSAGES)
def test_websocket_protocol_fuzz(server: tuple[str, _Errors], messages: list[bytes | str]) -> None:
    base_url, errors = server
    ws_url = base_url.replace("http://", "ws://") + "/v1/stream"
    answers, code = asyncio.run(_session(ws_url, messages))
    assert code in (1000, 1008), (code, answers)
    types = [a["type"] for a in answers]
    assert types and types[0] in ("started", "error")
    codes = {a.get("code") for a in answers if a["type"] == "error"}
    assert "internal" not in codes and "model_error" not in codes, answers
    assert codes <= {"bad_image", "too_large", "bad_message", "unauthorized", "resume_failed"}
    if types[-1] == "stopped":
        # Every received frame got exactly one answer, in order.
        frames = [
            a["frame"]
            for a in answers
            if a["type"] in ("horizon", "dropped") or (a["type"] == "error" and "frame" in a)
        ]
        assert sorted(frames) == list(range(answers[-1]["frames"]))
    assert errors.records == [], [r.getMessage() for r in errors.records]


# -- REST -------------------------------------------------------------------------------------------
_CONTENT_TYPES = st.sampled_from(
    ["image/png", "image/jpeg", "image/webp", "image/x-anything", "text/plain", "", None]
)
_QUERY = st.dictionaries(
    st.sampled_from(["fx", "fy", "cx", "cy", "other"]),
    st.one_of(st.text(max_size=8), _FLOATS.map(str)),
    max_size=5,
)


@settings(
    max_examples=80,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    body=st.one_of(_binary(), st.binary(max_size=70 * 1024).filter(lambda b: len(b) > 64 * 1024)),
    content_type=_CONTENT_TYPES,
    query=_QUERY,
    multipart=st.booleans(),
)
def test_rest_fuzz(
    server: tuple[str, _Errors],
    body: bytes,
    content_type: str | None,
    query: dict[str, str],
    multipart: bool,
) -> None:
    base_url, errors = server
    with httpx.Client(base_url=base_url, timeout=30) as client:
        if multipart:
            response = client.post(
                "/v1/horizon", params=query, files={"file": ("f", body, content_type or "")}
            )
        else:
            headers = {"Content-Type": content_type} if content_type is not None else {}
            response = client.post("/v1/horizon", params=query, content=body, headers=headers)
    assert response.status_code in (200, 400, 413, 415, 422), response.text
    payload = response.json()
    if response.status_code == 200:
        assert set(payload) >= {"image_size", "horizon", "pose", "latency_ms"}
    else:
        assert payload["error"]["code"] in (
            "bad_image",
            "bad_request",
            "too_large",
            "unsupported_media_type",
            "invalid_request",
        ), payload
    assert errors.records == [], [r.getMessage() for r in errors.records]


def test_the_fuzzed_server_still_serves(server: tuple[str, _Errors], tmp_path: Path) -> None:
    base_url, _ = server
    with httpx.Client(base_url=base_url, timeout=30) as client:
        response = client.post(
            "/v1/horizon", content=_PNGS[0], headers={"Content-Type": "image/png"}
        )
    assert response.status_code == 200
