"""The websocket protocol through Starlette's TestClient (the real-socket tests are in *_uvicorn)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from service_harness import (
    GatedEngine,
    Reference,
    assert_line,
    batch_tolerance_px,
    png_frames,
    wait_detached,
)
from starlette.websockets import WebSocketDisconnect

from horizon.geometry import Intrinsics, pose_from_horizon

ClientFactory = Callable[..., TestClient]


def _start(ws: Any, **fields: Any) -> dict[str, Any]:
    ws.send_text(json.dumps({"type": "start", **fields}))
    started = ws.receive_json()
    assert started["type"] == "started", started
    return started


def _close_code(ws: Any) -> int:
    with pytest.raises(WebSocketDisconnect) as info:
        for _ in range(50):
            ws.receive_json()
    return info.value.code


def test_stream_results_equal_the_model_stepped_by_hand(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    client = client_factory()
    reference = Reference(toy_models["temporal"])
    frames, encoded = png_frames(5, 1242, 375, seed=4)
    with client.websocket_connect("/v1/stream") as ws:
        started = _start(ws, smoothing=1.0)
        assert started["model"]["preset"] == "toy-temporal"
        assert started["resume_token"] and started["stream_id"]
        for index, (rgb, data) in enumerate(zip(frames, encoded, strict=True)):
            ws.send_text(json.dumps({"type": "meta", "seq": f"s{index}", "timestamp": index * 0.1}))
            ws.send_bytes(data)
            message = ws.receive_json()
            assert message["type"] == "horizon"
            assert message["frame"] == index
            assert message["seq"] == f"s{index}"
            assert message["timestamp"] == pytest.approx(index * 0.1)
            assert message["image_size"] == [1242, 375]
            assert message["dropped"] == 0
            assert message["latency_ms"] >= 0
            expected = reference.step(rgb)
            assert_line(message["horizon"], expected)
            assert_line(message["smoothed"], expected)  # smoothing 1.0 = off
            h = message["horizon"]
            assert h["offset_px"] == pytest.approx(expected.omega - 375 / 2)
            assert h["slope_deg"] == pytest.approx(expected.theta * 180 / 3.141592653589793)
            assert h["line"] == pytest.approx(list(expected.line()))
            pose = pose_from_horizon(expected, Intrinsics.default_for(1242, 375))
            assert message["pose"]["roll_deg"] == pytest.approx(pose.roll_deg)
            assert message["pose"]["pitch_deg"] == pytest.approx(pose.pitch_deg)
        ws.send_text(json.dumps({"type": "stop"}))
        stopped = ws.receive_json()
        assert stopped == {
            "type": "stopped",
            "frames": 5,
            "processed": 5,
            "dropped": 0,
            "errors": 0,
        }
        assert _close_code(ws) == 1000


def test_binary_first_message_starts_with_defaults(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    client = client_factory()
    frames, encoded = png_frames(2, 640, 480, seed=5)
    reference = Reference(toy_models["temporal"])
    with client.websocket_connect("/v1/stream") as ws:
        ws.send_bytes(encoded[0])
        started = ws.receive_json()
        assert started["type"] == "started" and started["next_frame"] == 0
        first = ws.receive_json()
        assert first["type"] == "horizon" and first["frame"] == 0 and "seq" not in first
        assert_line(first["horizon"], reference.step(frames[0]))
        ws.send_bytes(encoded[1])
        second = ws.receive_json()
        raw1 = reference.step(frames[1])
        assert_line(second["horizon"], raw1)
        # the second frame weighs max(alpha, 1/2) = 1/2 at the default alpha 0.5: their mean
        off = 0.5 * (first["horizon"]["offset_px"] + second["horizon"]["offset_px"])
        assert second["smoothed"]["offset_px"] == pytest.approx(off, abs=1e-6)


def test_reset_and_config_apply_in_order(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    client = client_factory()
    frames, encoded = png_frames(3, 400, 300, seed=6)
    reference = Reference(toy_models["temporal"])
    with client.websocket_connect("/v1/stream") as ws:
        _start(ws)
        for rgb, data in zip(frames, encoded, strict=True):
            ws.send_bytes(data)
            assert_line(ws.receive_json()["horizon"], reference.step(rgb))
        ws.send_text(json.dumps({"type": "reset"}))
        reference.reset()
        intrinsics = {"fx": 500.0, "fy": 500.0, "cx": 200.0, "cy": 150.0}
        ws.send_text(
            json.dumps(
                {
                    "type": "config",
                    "smoothing": 1.0,
                    "intrinsics": intrinsics,
                    "drop_policy": "none",
                }
            )
        )
        configured = ws.receive_json()
        assert configured == {
            "type": "configured",
            "smoothing": 1.0,
            "intrinsics": intrinsics,
            "drop_policy": "none",
            "calibration": {
                "enabled": True,
                "time_constant_frames": 200.0,
                "edges": True,
                "motion": True,
            },
        }
        ws.send_bytes(encoded[0])
        message = ws.receive_json()
        expected = reference.step(frames[0])
        assert message["frame"] == 3
        assert_line(message["horizon"], expected)
        assert_line(message["smoothed"], expected)
        pose = pose_from_horizon(expected, Intrinsics(500, 500, 200, 150))
        assert message["pose"]["pitch_deg"] == pytest.approx(pose.pitch_deg)
        ws.send_text(json.dumps({"type": "config", "intrinsics": None}))
        assert "intrinsics" not in ws.receive_json()


def test_two_interleaved_streams_do_not_share_state(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    client = client_factory()
    frames_a, encoded_a = png_frames(4, 640, 360, seed=7)
    frames_b, encoded_b = png_frames(4, 320, 480, seed=8)
    ref_a, ref_b = Reference(toy_models["temporal"]), Reference(toy_models["temporal"])
    with client.websocket_connect("/v1/stream") as a, client.websocket_connect("/v1/stream") as b:
        assert _start(a)["stream_id"] != _start(b)["stream_id"]
        for i in range(4):
            a.send_bytes(encoded_a[i])
            b.send_bytes(encoded_b[i])
            # the two streams' frames may share a micro-batch
            tol_a, tol_b = batch_tolerance_px(640, 360), batch_tolerance_px(320, 480)
            assert_line(b.receive_json()["horizon"], ref_b.step(frames_b[i]), tol=tol_b)
            assert_line(a.receive_json()["horizon"], ref_a.step(frames_a[i]), tol=tol_a)


def test_bad_frames_and_messages_leave_the_stream_untouched(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    client = client_factory(max_pixels=1000 * 1000, max_message_bytes=512 * 1024)
    frames, encoded = png_frames(2, 320, 240, seed=9)
    reference = Reference(toy_models["temporal"])
    huge = png_frames(1, 1200, 1000)[1][0]  # 1.2 Mpx > limit
    with client.websocket_connect("/v1/stream") as ws:
        _start(ws)
        ws.send_bytes(encoded[0])
        assert_line(ws.receive_json()["horizon"], reference.step(frames[0]))
        ws.send_bytes(b"\x89PNG\r\n\x1a\n garbage")
        error = ws.receive_json()
        assert (error["type"], error["code"], error["frame"]) == ("error", "bad_image", 1)
        ws.send_bytes(b"GIF89a....")
        assert ws.receive_json()["code"] == "bad_image"
        # a header that decodes nowhere: PNG signature + IHDR, then corrupt data
        corrupt = encoded[1][:40] + b"\x00" * 100
        ws.send_bytes(corrupt)
        assert ws.receive_json()["code"] == "bad_image"
        ws.send_bytes(huge)
        error = ws.receive_json()
        assert (error["code"], error["frame"]) == ("too_large", 4)
        ws.send_bytes(b"\xff\xd8" + b"\x00" * (512 * 1024))
        assert ws.receive_json()["code"] == "too_large"
        ws.send_text("not json")
        error = ws.receive_json()
        assert error["code"] == "bad_message" and "frame" not in error
        ws.send_text(json.dumps({"type": "config", "smoothing": 7}))
        assert ws.receive_json()["code"] == "bad_message"
        ws.send_text(json.dumps({"type": "start"}))
        assert ws.receive_json()["code"] == "bad_message"
        ws.send_bytes(encoded[1])
        message = ws.receive_json()
        assert message["frame"] == 6
        assert_line(message["horizon"], reference.step(frames[1]))  # state as after frame 0
        ws.send_text(json.dumps({"type": "stop"}))
        assert ws.receive_json() == {
            "type": "stopped",
            "frames": 7,
            "processed": 2,
            "dropped": 0,
            "errors": 5,
        }


def test_protocol_abuse_closes_with_1008(client_factory: ClientFactory) -> None:
    client = client_factory(max_consecutive_errors=3)
    with client.websocket_connect("/v1/stream") as ws:
        _start(ws)
        for _ in range(3):
            ws.send_text("{")
        assert _close_code(ws) == 1008


def test_full_server_closes_with_1013(client_factory: ClientFactory) -> None:
    client = client_factory(max_streams=1)
    with client.websocket_connect("/v1/stream") as first:
        _start(first)
        with client.websocket_connect("/v1/stream") as second:
            second.send_text(json.dumps({"type": "start"}))
            error = second.receive_json()
            assert (error["type"], error["code"]) == ("error", "overloaded")
            assert _close_code(second) == 1013


@pytest.mark.parametrize("how", ["header", "query"])
def test_api_keys(client_factory: ClientFactory, how: str) -> None:
    client = client_factory(api_keys="k1, secret")
    with client.websocket_connect("/v1/stream") as ws:
        ws.send_text(json.dumps({"type": "start"}))
        assert ws.receive_json()["code"] == "unauthorized"
        assert _close_code(ws) == 1008
    with client.websocket_connect("/v1/stream?token=wrong") as ws:
        assert ws.receive_json()["code"] == "unauthorized"
    if how == "header":
        ws_ctx = client.websocket_connect("/v1/stream", headers={"Authorization": "Bearer secret"})
    else:
        ws_ctx = client.websocket_connect("/v1/stream?token=secret")
    with ws_ctx as ws:
        _start(ws)


def test_latest_policy_drops_the_oldest_waiting_frame(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    engine = GatedEngine(toy_models["temporal"])
    client = client_factory(engine=engine)
    frames, encoded = png_frames(4, 320, 240, seed=10)
    reference = Reference(toy_models["temporal"])
    with client.websocket_connect("/v1/stream") as ws:
        _start(ws)
        ws.send_bytes(encoded[0])
        assert engine.entered.wait(5)  # frame 0 is in the model
        for data in encoded[1:]:
            ws.send_text(json.dumps({"type": "meta", "seq": 100}))
            ws.send_bytes(data)
        assert ws.receive_json() == {"type": "dropped", "frame": 1, "seq": 100}
        assert ws.receive_json() == {"type": "dropped", "frame": 2, "seq": 100}
        engine.gate.set()
        first, last = ws.receive_json(), ws.receive_json()
        assert (first["frame"], last["frame"]) == (0, 3)
        assert last["dropped"] == 2
        assert_line(first["horizon"], reference.step(frames[0]))
        assert_line(last["horizon"], reference.step(frames[3]))  # dropped frames never ran
    metrics = client.get("/metrics").text
    assert "horizon_dropped_frames_total 2.0" in metrics


def test_none_policy_never_drops(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    engine = GatedEngine(toy_models["temporal"])
    client = client_factory(engine=engine, drop_policy="none")
    frames, encoded = png_frames(5, 320, 240, seed=11)
    reference = Reference(toy_models["temporal"])
    with client.websocket_connect("/v1/stream") as ws:
        _start(ws)
        ws.send_bytes(encoded[0])
        assert engine.entered.wait(5)
        for data in encoded[1:]:
            ws.send_bytes(data)
        time.sleep(0.1)
        engine.gate.set()
        for index, rgb in enumerate(frames):
            message = ws.receive_json()
            assert (message["type"], message["frame"], message["dropped"]) == ("horizon", index, 0)
            assert_line(message["horizon"], reference.step(rgb))


def test_max_in_flight_one_drops_the_arriving_frame(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    engine = GatedEngine(toy_models["temporal"])
    client = client_factory(engine=engine, max_in_flight=1)
    _, encoded = png_frames(2, 160, 120, seed=12)
    with client.websocket_connect("/v1/stream") as ws:
        _start(ws)
        ws.send_bytes(encoded[0])
        assert engine.entered.wait(5)
        ws.send_bytes(encoded[1])
        assert ws.receive_json() == {"type": "dropped", "frame": 1}
        engine.gate.set()
        assert ws.receive_json()["frame"] == 0


def _wait_detached(client: TestClient, stream_id: str) -> None:
    wait_detached(client.app.state.context.registry, stream_id)  # type: ignore[attr-defined]


def test_resume_continues_state_and_frame_numbers(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    client = client_factory()
    frames, encoded = png_frames(5, 480, 320, seed=13)
    reference = Reference(toy_models["temporal"])
    with client.websocket_connect("/v1/stream") as ws:
        started = _start(ws, smoothing=1.0)
        for rgb, data in zip(frames[:3], encoded[:3], strict=True):
            ws.send_bytes(data)
            assert_line(ws.receive_json()["horizon"], reference.step(rgb))
    _wait_detached(client, started["stream_id"])
    token = started["resume_token"]
    with client.websocket_connect("/v1/stream") as ws:
        wrong = {"stream_id": started["stream_id"], "resume_token": "nope"}
        ws.send_text(json.dumps({"type": "start", **wrong}))
        assert ws.receive_json()["code"] == "unauthorized"
        assert _close_code(ws) == 1008
    with client.websocket_connect("/v1/stream") as ws:
        resumed = _start(ws, stream_id=started["stream_id"], resume_token=token)
        assert resumed["resumed"] is True and resumed["next_frame"] == 3
        for index in (3, 4):
            ws.send_bytes(encoded[index])
            message = ws.receive_json()
            assert message["frame"] == index
            assert_line(message["horizon"], reference.step(frames[index]))
        ws.send_text(json.dumps({"type": "stop"}))
        assert ws.receive_json()["frames"] == 5
    with client.websocket_connect("/v1/stream") as ws:  # a stopped stream is gone
        ws.send_text(
            json.dumps({"type": "start", "stream_id": started["stream_id"], "resume_token": token})
        )
        assert ws.receive_json()["code"] == "resume_failed"


def test_resume_after_ttl_fails(client_factory: ClientFactory) -> None:
    client = client_factory(resume_ttl_s=0)
    with client.websocket_connect("/v1/stream") as ws:
        started = _start(ws)
    time.sleep(0.05)
    with client.websocket_connect("/v1/stream") as ws:
        ws.send_text(
            json.dumps(
                {
                    "type": "start",
                    "stream_id": started["stream_id"],
                    "resume_token": started["resume_token"],
                }
            )
        )
        assert ws.receive_json()["code"] == "resume_failed"
        assert _close_code(ws) == 1008


def test_idle_stream_is_closed_and_resumable(client_factory: ClientFactory) -> None:
    client = client_factory(idle_timeout_s=0.2)
    with client.websocket_connect("/v1/stream") as ws:
        started = _start(ws)
        error = ws.receive_json()
        assert error["code"] == "idle_timeout"
        assert _close_code(ws) == 1000
    _wait_detached(client, started["stream_id"])


def test_stateless_model_streams(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    client = client_factory(model="stateless")
    frames, encoded = png_frames(2, 300, 200, seed=14)
    reference = Reference(toy_models["stateless"])
    with client.websocket_connect("/v1/stream") as ws:
        started = _start(ws)
        assert started["model"]["temporal"] is False
        for rgb, data in zip(frames, encoded, strict=True):
            ws.send_bytes(data)
            assert_line(ws.receive_json()["horizon"], reference.step(rgb))


def test_flooding_control_messages_closes_with_1008(
    client_factory: ClientFactory, toy_models: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    import service.pipeline

    monkeypatch.setattr(service.pipeline, "MAX_QUEUED", 5)
    engine = GatedEngine(toy_models["temporal"])
    client = client_factory(engine=engine)
    _, encoded = png_frames(1, 160, 120)
    with client.websocket_connect("/v1/stream") as ws:
        _start(ws)
        ws.send_bytes(encoded[0])
        assert engine.entered.wait(5)
        for _ in range(6):
            ws.send_text(json.dumps({"type": "reset"}))
        error = ws.receive_json()
        assert error["code"] == "bad_message" and "wait to be processed" in error["message"]
        engine.gate.set()
        assert _close_code(ws) == 1008


def test_silent_client_is_closed_before_starting(client_factory: ClientFactory) -> None:
    client = client_factory(idle_timeout_s=0.2)
    with client.websocket_connect("/v1/stream") as ws:
        assert ws.receive_json()["code"] == "idle_timeout"
        assert _close_code(ws) == 1000


def test_static_page_is_mounted_when_present(
    toy_models: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from service_harness import make_settings

    import service.app

    (tmp_path / "index.html").write_text("<h1>horizon</h1>")
    monkeypatch.setattr(service.app, "STATIC_DIR", tmp_path)
    with TestClient(service.app.create_app(make_settings(toy_models["temporal"]))) as client:
        assert client.get("/").text == "<h1>horizon</h1>"
        assert client.get("/healthz").json() == {"status": "ok"}
        assert client.get("/docs").status_code == 200
        with client.websocket_connect("/v1/stream") as ws:
            _start(ws)
