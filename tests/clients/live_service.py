"""Test helpers for the clients and the page: a tiny ONNX model, a real service process, a lossy proxy.

* :func:`build_tiny_model`: an ONNX model following :mod:`horizon.model_metadata` built with
  ``onnx.helper`` (no torch). Its offset depends on the image (brighter means lower) and on a
  one-number recurrent state that counts frames, so a resumed stream continues its count.
* :class:`ServiceProcess` (from :mod:`service.process`): ``horizon serve`` in a subprocess on a
  free loopback port, configured through ``HORIZON_*`` variables, waited for on ``/readyz``.
* :class:`DroppingProxy`: a TCP proxy that cuts its first connection after a number of bytes from
  the client, to test reconnect and resume against the real service.
"""

from __future__ import annotations

import contextlib
import json
import socket
import threading
from pathlib import Path
from typing import Any

import onnx
from onnx import TensorProto, helper

from horizon.model_metadata import METADATA_KEY, ModelMetadata, state_specs
from service.process import ServiceProcess, free_port

__all__ = ["DroppingProxy", "ServiceProcess", "build_tiny_model", "free_port", "read_jsonl"]

INPUT_WIDTH, INPUT_HEIGHT = 64, 32
# Offset per frame of state: a stream's n-th frame is n * STATE_STEP lower than a fresh one.
STATE_STEP = 0.001


def build_tiny_model(path: Path, training: dict[str, object] | None = None) -> Path:
    """Write a tiny temporal horizon model to ``path``.

    ``omega = 0.2 * (mean(image) / 255 - 0.5) + STATE_STEP * h``, ``theta = 0.05`` rad, and the state
    ``h`` (shape ``(N, 1, 1, 1)``) counts frames; ``c`` passes through.
    """
    specs = state_specs([(1, 1, 1), (1, 1, 1)])
    nodes = [
        helper.make_node("Cast", ["image"], ["image_f"], to=TensorProto.FLOAT),
        helper.make_node("ReduceMean", ["image_f", "axes_hwc"], ["mean"], keepdims=0),
        helper.make_node("Div", ["mean", "c255"], ["mean01"]),
        helper.make_node("Sub", ["mean01", "c05"], ["centred"]),
        helper.make_node("Mul", ["centred", "c02"], ["brightness"]),
        helper.make_node("ReduceMean", ["h_in_0", "axes_hwc"], ["h_mean"], keepdims=0),
        helper.make_node("Mul", ["h_mean", "step"], ["drift"]),
        helper.make_node("Add", ["brightness", "drift"], ["omega"]),
        helper.make_node("Mul", ["mean", "c0"], ["zero"]),
        helper.make_node("Add", ["zero", "slope"], ["theta"]),
        helper.make_node("Add", ["h_in_0", "c1"], ["h_out_0"]),
        helper.make_node("Identity", ["c_in_0"], ["c_out_0"]),
    ]
    initializers = [
        helper.make_tensor("axes_hwc", TensorProto.INT64, [3], [1, 2, 3]),
        scalar("c255", 255.0),
        scalar("c05", 0.5),
        scalar("c02", 0.2),
        scalar("step", STATE_STEP),
        scalar("c0", 0.0),
        scalar("slope", 0.05),
        scalar("c1", 1.0),
    ]
    graph = helper.make_graph(
        nodes,
        "tiny_horizon",
        [
            helper.make_tensor_value_info(
                "image", TensorProto.UINT8, ["N", INPUT_HEIGHT, INPUT_WIDTH, 3]
            ),
            state_type("h_in_0"),
            state_type("c_in_0"),
        ],
        [
            helper.make_tensor_value_info("omega", TensorProto.FLOAT, ["N"]),
            helper.make_tensor_value_info("theta", TensorProto.FLOAT, ["N"]),
            state_type("h_out_0"),
            state_type("c_out_0"),
        ],
        initializers,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 9
    metadata = ModelMetadata(
        preset="tiny-test",
        input_width=INPUT_WIDTH,
        input_height=INPUT_HEIGHT,
        fit="letterbox",
        states=tuple(specs),
        training=dict(training or {}),
    )
    helper.set_model_props(model, {METADATA_KEY: metadata.to_json()})
    onnx.checker.check_model(model)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(path))
    return path


def scalar(name: str, value: float) -> onnx.TensorProto:
    return helper.make_tensor(name, TensorProto.FLOAT, [], [value])


def state_type(name: str) -> onnx.ValueInfoProto:
    return helper.make_tensor_value_info(name, TensorProto.FLOAT, ["N", 1, 1, 1])


class DroppingProxy:
    """A loopback TCP proxy to ``target_port`` that cuts its first connection after ``cut_after`` bytes.

    Later connections pass everything. ``connections`` counts the connections accepted.
    """

    def __init__(self, target_port: int, cut_after: int) -> None:
        self.target_port = target_port
        self.cut_after = cut_after
        self.connections = 0
        self.port = free_port()
        self._listener = socket.create_server(("127.0.0.1", self.port))
        self._listener.settimeout(0.2)
        self._running = True
        self._thread = threading.Thread(target=self._serve, daemon=True)

    @property
    def ws_url(self) -> str:
        return f"ws://127.0.0.1:{self.port}/v1/stream"

    def _serve(self) -> None:
        while self._running:
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            self.connections += 1
            limit = self.cut_after if self.connections == 1 else None
            upstream = socket.create_connection(("127.0.0.1", self.target_port))
            for sock in (client, upstream):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            pair = (client, upstream)
            threading.Thread(
                target=self._pump, args=(client, upstream, limit, pair), daemon=True
            ).start()
            threading.Thread(
                target=self._pump, args=(upstream, client, None, pair), daemon=True
            ).start()

    @staticmethod
    def _pump(
        source: socket.socket,
        sink: socket.socket,
        limit: int | None,
        pair: tuple[socket.socket, socket.socket],
    ) -> None:
        passed = 0
        try:
            while True:
                data = source.recv(65536)
                if not data:
                    break
                if limit is not None and passed + len(data) > limit:
                    break  # cut: neither side gets a closing handshake
                sink.sendall(data)
                passed += len(data)
        except OSError:
            pass
        for sock in pair:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()

    def __enter__(self) -> DroppingProxy:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._running = False
        self._listener.close()
        self._thread.join(timeout=2)


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
