"""REST: POST /v1/horizon (raw and multipart), error format and codes, models, health, metrics."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from service_harness import Reference, assert_line, png_frames

from horizon.geometry import Intrinsics, pose_from_horizon

ClientFactory = Callable[..., TestClient]


def _error(response: object, status: int, code: str) -> None:
    assert response.status_code == status, response.text  # type: ignore[attr-defined]
    body = response.json()  # type: ignore[attr-defined]
    assert set(body) == {"error"} and body["error"]["code"] == code, body
    assert body["error"]["message"]


def test_raw_body_and_multipart_give_the_single_frame_answer(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    client = client_factory()
    frames, encoded = png_frames(1, 1280, 720, seed=20)
    expected = Reference(toy_models["temporal"]).step(frames[0])  # zero initial state
    raw = client.post("/v1/horizon", content=encoded[0], headers={"Content-Type": "image/png"})
    assert raw.status_code == 200, raw.text
    body = raw.json()
    assert set(body) == {"image_size", "horizon", "pose", "latency_ms"}
    assert body["image_size"] == [1280, 720]
    assert_line(body["horizon"], expected)
    pose = pose_from_horizon(expected, Intrinsics.default_for(1280, 720))
    assert body["pose"]["roll_deg"] == pytest.approx(pose.roll_deg)
    form = client.post("/v1/horizon", files={"file": ("f.png", encoded[0], "image/png")})
    assert form.status_code == 200, form.text
    assert form.json()["horizon"] == body["horizon"]
    k = {"fx": 900.0, "fy": 900.0, "cx": 600.0, "cy": 400.0}
    with_k = client.post(
        "/v1/horizon", params=k, content=encoded[0], headers={"Content-Type": "image/png"}
    )
    pose_k = pose_from_horizon(expected, Intrinsics(**k))
    assert with_k.json()["pose"]["pitch_deg"] == pytest.approx(pose_k.pitch_deg)


def test_rest_errors(client_factory: ClientFactory) -> None:
    client = client_factory(max_pixels=500 * 500, max_message_bytes=256 * 1024)
    _, encoded = png_frames(1, 320, 240)
    big = png_frames(1, 600, 600)[1][0]
    png = {"Content-Type": "image/png"}
    _error(
        client.post("/v1/horizon", content=b"\x89PNG\r\n\x1a\nxx", headers=png), 400, "bad_image"
    )
    _error(client.post("/v1/horizon", content=big, headers=png), 413, "too_large")
    _error(client.post("/v1/horizon", content=b"\0" * (300 * 1024), headers=png), 413, "too_large")
    _error(
        client.post("/v1/horizon", content=encoded[0], headers={"Content-Type": "text/plain"}),
        415,
        "unsupported_media_type",
    )
    _error(
        client.post("/v1/horizon", content=b"GIF89a.....", headers={"Content-Type": "image/gif"}),
        415,
        "unsupported_media_type",
    )
    _error(
        client.post("/v1/horizon", params={"fx": 100}, content=encoded[0], headers=png),
        422,
        "invalid_request",
    )
    _error(
        client.post(
            "/v1/horizon",
            params={"fx": -1, "fy": 1, "cx": 0, "cy": 0},
            content=encoded[0],
            headers=png,
        ),
        422,
        "invalid_request",
    )
    _error(
        client.post("/v1/horizon", files={"other": ("f.png", encoded[0])}), 422, "invalid_request"
    )
    _error(client.get("/v1/nothing"), 404, "not_found")


def test_rest_auth_and_open_health(client_factory: ClientFactory) -> None:
    client = client_factory(api_keys="secret")
    _, encoded = png_frames(1, 160, 120)
    png = {"Content-Type": "image/png"}
    _error(client.post("/v1/horizon", content=encoded[0], headers=png), 401, "unauthorized")
    wrong = {**png, "Authorization": "Bearer nope"}
    _error(client.post("/v1/horizon", content=encoded[0], headers=wrong), 401, "unauthorized")
    _error(client.get("/v1/models"), 401, "unauthorized")
    good = {**png, "Authorization": "Bearer secret"}
    assert client.post("/v1/horizon", content=encoded[0], headers=good).status_code == 200
    assert client.get("/v1/models", headers=good).status_code == 200
    for path in ("/healthz", "/readyz", "/metrics"):
        assert client.get(path).status_code == 200


def test_models_health_metrics_docs(client_factory: ClientFactory) -> None:
    client = client_factory()
    models = client.get("/v1/models").json()["models"]
    assert len(models) == 1
    model = models[0]
    assert (model["preset"], model["input_width"], model["input_height"]) == (
        "toy-temporal",
        96,
        48,
    )
    assert [s["input"] for s in model["metadata"]["states"]] == [
        "h_in_0",
        "c_in_0",
        "h_in_1",
        "c_in_1",
    ]
    assert client.get("/healthz").json() == {"status": "ok"}
    assert client.get("/readyz").json()["status"] == "ready"
    _, encoded = png_frames(1, 160, 120)
    client.post("/v1/horizon", content=encoded[0], headers={"Content-Type": "image/png"})
    client.post("/v1/horizon", content=b"junk", headers={"Content-Type": "image/png"})
    with client.websocket_connect("/v1/stream") as ws:
        ws.send_bytes(encoded[0])
        ws.receive_json()
        ws.receive_json()
        text = client.get("/metrics").text
        assert "horizon_active_streams 1.0" in text
    text = client.get("/metrics").text
    for name in (
        'horizon_frames_total{transport="rest"} 1.0',
        'horizon_frames_total{transport="websocket"} 1.0',
        'horizon_errors_total{code="bad_image"} 1.0',
        "horizon_dropped_frames_total 0.0",
        "horizon_frame_latency_seconds_bucket",
        "horizon_batch_size_bucket",
    ):
        assert name in text, name
    assert client.get("/docs").status_code == 200
    spec = client.get("/openapi.json").json()
    body = spec["paths"]["/v1/horizon"]["post"]["requestBody"]["content"]
    assert {"image/*", "multipart/form-data"} <= set(body)


def test_rest_refuses_images_beyond_its_in_flight_limit_with_503_and_retry_after(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    import threading

    from service.engine import Engine

    entered, release = threading.Event(), threading.Event()

    class HeldEngine(Engine):
        def prepare_encoded(self, data, header, reduce=True):  # type: ignore[no-untyped-def]
            entered.set()  # the first image is now in flight, held in the decode pool
            assert release.wait(30)
            return super().prepare_encoded(data, header, reduce)

    client = client_factory(engine=HeldEngine(toy_models["temporal"]), max_rest_in_flight=1)
    _, encoded = png_frames(2, 320, 180, seed=21)
    headers = {"Content-Type": "image/png"}
    answers: list[object] = []
    first = threading.Thread(
        target=lambda: answers.append(
            client.post("/v1/horizon", content=encoded[0], headers=headers)
        )
    )
    first.start()
    try:
        assert entered.wait(30)
        refused = client.post("/v1/horizon", content=encoded[1], headers=headers)
        _error(refused, 503, "overloaded")
        assert refused.headers["Retry-After"] == "1"
    finally:
        release.set()
        first.join(30)
    assert answers and answers[0].status_code == 200  # type: ignore[attr-defined]
    # The slot is free again once the first answer is out.
    again = client.post("/v1/horizon", content=encoded[1], headers=headers)
    assert again.status_code == 200, again.text
    assert 'code="overloaded"' in client.get("/metrics").text
