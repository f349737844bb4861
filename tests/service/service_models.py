"""Tiny ONNX models that follow the export contract, built with ``onnx.helper`` (no torch).

* :func:`temporal_model`: ``image`` -> per-image means; four states ``h_in_0/c_in_0/h_in_1/c_in_1``
  ``(N, 4, 2, 3)`` updated by simple arithmetic (``h_out_0 = tanh(0.5 h_in_0 + mean + k)``...);
  ``omega``/``theta`` depend on the image and the state, so any state mix-up shows.
* :func:`stateless_model`: a single-frame model (no state).
* :func:`line_model`: *measures* the horizon of a synthetic sky/ground image (:func:`sky_ground_image`:
  red = sky coverage, green = ground coverage, padding 0): per column ``y = (H + sky - ground) / 2``,
  a weighted least-squares line over the content columns, ``omega = (y(W/2) - H/2) / H``,
  ``theta = atan(-dy/dx)``. Serving it end to end must return the line the image was drawn with.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from horizon.geometry import Horizon
from horizon.model_metadata import METADATA_KEY, ModelMetadata, state_specs

OPSET = 18
STATE_SHAPE = (4, 2, 3)


class _Graph:
    def __init__(self) -> None:
        self.nodes: list[onnx.NodeProto] = []
        self.inits: list[onnx.TensorProto] = []
        self._n = 0

    def const(self, value: object, dtype: type = np.float32) -> str:
        self._n += 1
        name = f"const_{self._n}"
        self.inits.append(numpy_helper.from_array(np.asarray(value, dtype=dtype), name))
        return name

    def op(self, op_type: str, *inputs: str, out: str | None = None, **attrs: Any) -> str:
        self._n += 1
        name = out or f"t_{self._n}"
        self.nodes.append(helper.make_node(op_type, list(inputs), [name], **attrs))
        return name

    def axes(self, *axes: int) -> str:
        return self.const(list(axes), np.int64)


def _save(
    graph: _Graph,
    inputs: list[onnx.ValueInfoProto],
    outputs: list[onnx.ValueInfoProto],
    meta: ModelMetadata,
    path: Path,
) -> Path:
    g = helper.make_graph(graph.nodes, "toy", inputs, outputs, graph.inits)
    model = helper.make_model(g, opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = 10
    helper.set_model_props(model, {METADATA_KEY: meta.to_json()})
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def _image_input(batch: int | str, width: int, height: int) -> onnx.ValueInfoProto:
    return helper.make_tensor_value_info("image", TensorProto.UINT8, [batch, height, width, 3])


def temporal_model(
    path: Path, width: int = 96, height: int = 48, fit: str = "letterbox", batch: int | str = "N"
) -> Path:
    """The toy recurrent model (see the module docstring); ``batch`` may be fixed (e.g. 1)."""
    g = _Graph()
    x = g.op("Mul", g.op("Cast", "image", to=TensorProto.FLOAT), g.const(1.0 / 255.0))
    mean = g.op("ReduceMean", x, g.axes(1, 2, 3), keepdims=1)  # (N,1,1,1)
    channel = g.op("ReduceMean", x, g.axes(1, 2), keepdims=0)  # (N,3)
    colour = g.op("Reshape", g.op("MatMul", channel, g.const([[1.0], [0.0], [-1.0]])), g.axes(-1))
    left = g.op("Slice", x, g.axes(0), g.axes(width // 2), g.axes(2))
    left_mean = g.op("ReduceMean", left, g.axes(1, 2, 3), keepdims=0)  # (N,)
    k0 = g.const(np.linspace(-0.5, 0.5, math.prod(STATE_SHAPE)).reshape(STATE_SHAPE))
    h0 = g.op(
        "Tanh",
        g.op("Add", g.op("Mul", "h_in_0", g.const(0.5)), g.op("Add", mean, k0)),
        out="h_out_0",
    )
    c0 = g.op(
        "Add",
        g.op("Mul", "c_in_0", g.const(0.9)),
        g.op("Mul", mean, g.const(0.1)),
        out="c_out_0",
    )
    h1 = g.op(
        "Tanh",
        g.op("Add", g.op("Mul", "h_in_1", g.const(0.3)), g.op("Mul", h0, g.const(0.7))),
        out="h_out_1",
    )
    g.op(
        "Add",
        g.op("Mul", "c_in_1", g.const(0.8)),
        g.op("Mul", g.op("Sub", h1, c0), g.const(0.25)),
        out="c_out_1",
    )
    f1 = g.op("ReduceMean", h1, g.axes(1, 2, 3), keepdims=0)
    f2 = g.op("ReduceMean", "c_out_1", g.axes(1, 2, 3), keepdims=0)
    omega = g.op(
        "Add",
        g.op("Add", g.op("Mul", f1, g.const(0.2)), g.op("Mul", f2, g.const(0.3))),
        g.op("Mul", g.op("Sub", left_mean, g.const(0.5)), g.const(0.2)),
        out="omega",
    )
    g.op(
        "Add",
        g.op("Mul", colour, g.const(0.3)),
        g.op("Mul", g.op("Sub", f2, f1), g.const(0.1)),
        out="theta",
    )
    del omega
    states = state_specs([STATE_SHAPE] * 4)
    shape = [batch, *STATE_SHAPE]
    inputs = [_image_input(batch, width, height)] + [
        helper.make_tensor_value_info(s.input, TensorProto.FLOAT, shape) for s in states
    ]
    outputs = [
        helper.make_tensor_value_info("omega", TensorProto.FLOAT, [batch]),
        helper.make_tensor_value_info("theta", TensorProto.FLOAT, [batch]),
    ] + [helper.make_tensor_value_info(s.output, TensorProto.FLOAT, shape) for s in states]
    meta = ModelMetadata(
        preset="toy-temporal",
        input_width=width,
        input_height=height,
        fit=fit,
        temporal=True,
        states=tuple(states),
    )
    return _save(g, inputs, outputs, meta, path)


def stateless_model(path: Path, width: int = 96, height: int = 48) -> Path:
    """A single-frame toy model: ``omega``/``theta`` from image means only."""
    g = _Graph()
    x = g.op("Mul", g.op("Cast", "image", to=TensorProto.FLOAT), g.const(1.0 / 255.0))
    channel = g.op("ReduceMean", x, g.axes(1, 2), keepdims=0)  # (N,3)
    g.op(
        "Reshape",
        g.op("MatMul", channel, g.const([[0.2], [-0.1], [0.05]])),
        g.axes(-1),
        out="omega",
    )
    g.op(
        "Reshape",
        g.op("MatMul", channel, g.const([[0.1], [0.1], [-0.2]])),
        g.axes(-1),
        out="theta",
    )
    inputs = [_image_input("N", width, height)]
    outputs = [
        helper.make_tensor_value_info("omega", TensorProto.FLOAT, ["N"]),
        helper.make_tensor_value_info("theta", TensorProto.FLOAT, ["N"]),
    ]
    meta = ModelMetadata(
        preset="toy-single", input_width=width, input_height=height, fit="letterbox", temporal=False
    )
    return _save(g, inputs, outputs, meta, path)


def line_model(path: Path, width: int = 512, height: int = 256, fit: str = "letterbox") -> Path:
    """A model that measures the line of a :func:`sky_ground_image` (pad value 0)."""
    g = _Graph()
    x = g.op("Cast", "image", to=TensorProto.FLOAT)
    sky = g.op("ReduceSum", g.op("Gather", x, g.const(0, np.int64), axis=3), g.axes(1), keepdims=0)
    ground = g.op(
        "ReduceSum", g.op("Gather", x, g.const(1, np.int64), axis=3), g.axes(1), keepdims=0
    )
    sky = g.op("Mul", sky, g.const(1.0 / 255.0))  # (N, W)
    ground = g.op("Mul", ground, g.const(1.0 / 255.0))
    total = g.op("Add", sky, ground)
    peak = g.op("ReduceMax", total, g.axes(1), keepdims=1)
    weight = g.op(
        "Cast", g.op("Greater", total, g.op("Mul", peak, g.const(0.99))), to=TensorProto.FLOAT
    )
    y = g.op("Mul", g.op("Add", g.op("Sub", sky, ground), g.const(float(height))), g.const(0.5))
    xs = g.const(np.arange(width, dtype=np.float32) + 0.5)

    def wsum(term: str) -> str:
        return g.op("ReduceSum", g.op("Mul", weight, term), g.axes(1), keepdims=0)

    sw = g.op("ReduceSum", weight, g.axes(1), keepdims=0)
    sx, sy = wsum(xs), wsum(y)
    sxx, sxy = wsum(g.op("Mul", xs, xs)), wsum(g.op("Mul", y, xs))
    num = g.op("Sub", g.op("Mul", sw, sxy), g.op("Mul", sx, sy))
    den = g.op("Sub", g.op("Mul", sw, sxx), g.op("Mul", sx, sx))
    b = g.op("Div", num, den)
    a = g.op("Div", g.op("Sub", sy, g.op("Mul", b, sx)), sw)
    centre = g.op("Add", a, g.op("Mul", b, g.const(width / 2.0)))
    g.op("Div", g.op("Sub", centre, g.const(height / 2.0)), g.const(float(height)), out="omega")
    g.op("Atan", g.op("Neg", b), out="theta")
    inputs = [_image_input("N", width, height)]
    outputs = [
        helper.make_tensor_value_info("omega", TensorProto.FLOAT, ["N"]),
        helper.make_tensor_value_info("theta", TensorProto.FLOAT, ["N"]),
    ]
    meta = ModelMetadata(
        preset="toy-line",
        input_width=width,
        input_height=height,
        fit=fit,
        pad_value=0,
        temporal=False,
    )
    return _save(g, inputs, outputs, meta, path)


def sky_ground_image(horizon: Horizon, samples: int = 8) -> np.ndarray:
    """RGB uint8 image of ``horizon``'s size: red = sky coverage above the line, green = ground.

    Each pixel's coverage is averaged over ``samples`` sub-columns, so a column's red sum is the
    line's y at the column centre (in pixels) whenever the line stays inside the image.
    """
    width, height = int(horizon.width), int(horizon.height)
    offsets = (np.arange(samples) + 0.5) / samples
    xs = (np.arange(width)[:, None] + offsets[None, :]).reshape(-1)
    ys = np.asarray(horizon.y_at(xs)).reshape(width, samples)
    rows = np.arange(height, dtype=np.float64)[:, None, None]
    coverage = np.clip(ys[None, :, :] - rows, 0.0, 1.0).mean(axis=2)  # (H, W)
    red = np.rint(coverage * 255.0).astype(np.uint8)
    image = np.zeros((height, width, 3), dtype=np.uint8)
    image[..., 0] = red
    image[..., 1] = 255 - red
    return image


def encode(rgb: np.ndarray, ext: str = ".png", quality: int = 90) -> bytes:
    """Encode an RGB image (PNG lossless by default; ``.jpg``/``.webp`` with ``quality``)."""
    params: list[int] = []
    if ext == ".jpg":
        params = [cv2.IMWRITE_JPEG_QUALITY, quality]
    elif ext == ".webp":
        params = [cv2.IMWRITE_WEBP_QUALITY, quality]
    ok, buffer = cv2.imencode(ext, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ValueError(f"OpenCV could not encode {ext}")
    return buffer.tobytes()


def random_frames(count: int, width: int, height: int, seed: int = 0) -> list[np.ndarray]:
    """Smooth random RGB frames (so that resizing keeps their content)."""
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(count):
        small = rng.integers(0, 256, size=(6, 8, 3), dtype=np.uint8)
        frames.append(cv2.resize(small, (width, height), interpolation=cv2.INTER_LINEAR))
    return frames


def vertical_scene(
    up: np.ndarray, k: np.ndarray, width: int, height: int, count: int = 40, seed: int = 0
) -> np.ndarray:
    """An RGB frame of ``count`` bright bars, each along the line to the zenith ``k @ up`` of a
    camera with intrinsics ``k`` (bars 70 px long at 640 px wide, scaled with ``width``; sub-pixel
    ends): what ``horizon.edges`` reads a roll from. tests/test_edges.py draws the same kind of
    scene for the library's tests (the service's tests must not import from outside their folder)."""
    rng = np.random.default_rng(seed)
    v = np.asarray(k, dtype=np.float64) @ np.asarray(up, dtype=np.float64)
    scale = width / 640.0
    grey = np.zeros((height, width), dtype=np.uint8)
    margin = 40 * scale
    for _ in range(count):
        mid = rng.uniform([margin, margin], [width - margin, height - margin])
        d = v[:2] - mid * v[2]
        d = 35.0 * scale * d / np.linalg.norm(d)
        a, b = np.round(16 * (mid - d)).astype(int), np.round(16 * (mid + d)).astype(int)
        thick = max(1, round(3 * scale))
        cv2.line(grey, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 255, thick, cv2.LINE_AA, 4)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB)


WALL_M = 4.0  # travel_frame's walls, either side of the camera's start


def camera_rotation(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """World-to-camera rotation (x right, y down, z forward in both) of a camera rolled about its
    axis, pitched and yawed from a level one looking along the world's +z."""
    r, p, w = (math.radians(a) for a in (roll_deg, pitch_deg, yaw_deg))
    roll = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    pitch = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    yaw = np.array([[math.cos(w), 0, math.sin(w)], [0, 1, 0], [-math.sin(w), 0, math.cos(w)]])
    return roll @ pitch @ yaw


def travel_frame(
    rotation: np.ndarray,
    k: np.ndarray,
    width: int,
    height: int,
    centre: tuple[float, float, float],
    seed: int = 0,
    supersample: int = 3,
) -> np.ndarray:
    """An RGB frame of a camera at ``centre`` (metres; y down) with world-to-camera ``rotation``
    in a textured street: a ground plane 1.5 m below the camera's start and walls 4 m to either
    side, each tiled with random grey blocks of 0.8 m, grey sky and fog beyond 50 m, rendered
    ``supersample`` x ``supersample`` times per pixel and averaged. Frames of one ``seed`` show
    one street, so a moving camera sees parallax: what ``horizon.motion`` reads the direction of
    travel from."""
    tile = np.random.default_rng(seed).integers(30, 226, size=(64, 64)).astype(np.float64)
    n = supersample
    fine = (np.arange(width * n, dtype=np.float64) + 0.5) / n - 0.5
    rows = (np.arange(height * n, dtype=np.float64) + 0.5) / n - 0.5
    xs, ys = np.meshgrid(fine, rows)
    pixels = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])
    rays = rotation.T @ np.linalg.inv(k) @ pixels
    c = np.asarray(centre, dtype=np.float64)[:, None]
    best = np.full(xs.size, np.inf)
    value = np.full(xs.size, 128.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis, level, (a, b) in ((1, 1.5, (0, 2)), (0, WALL_M, (2, 1)), (0, -WALL_M, (2, 1))):
            t = (level - c[axis]) / rays[axis]
            t = np.where(np.isfinite(t) & (t > 0), t, np.inf)
            hit = c + t * rays
            near = (t < best) & (np.linalg.norm(hit - c, axis=0) < 50.0)
            u = np.floor(np.where(near, hit[a], 0) / 0.8).astype(np.int64) % 64
            v = np.floor(np.where(near, hit[b], 0) / 0.8).astype(np.int64) % 64
            value = np.where(near, tile[u, v], value)
            best = np.where(near, t, best)
    grey = value.reshape(height, n, width, n).mean(axis=(1, 3)).round().astype(np.uint8)
    return np.repeat(grey[:, :, None], 3, axis=2)
