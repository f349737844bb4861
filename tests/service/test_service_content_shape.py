"""Content-shaped models in the service (issue 31): each stream runs at its own input shape.

The model is the export helper's tiny content-shaped golden (``tests/golden/tiny_content.onnx``:
width rule 96, stride 8, sides 16..192). Frames of 1242x375 choose 96x32, frames of 640x480 choose
96x72. The reference steps the ONNX graph by hand at a stream's shape, state fed back.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
import onnxruntime as ort
import pytest
import service_models
from fastapi.testclient import TestClient
from service_harness import assert_line, make_settings, png_frames, running_server, ws_url
from websockets.asyncio.client import connect

from horizon.geometry import GeometryError, Horizon, ImageFit, Intrinsics, Pose, horizon_from_pose
from horizon.model_metadata import METADATA_KEY, ModelMetadata
from service.app import create_app
from service.batching import InferenceScheduler, ShapeQueue, _Request
from service.engine import Engine, StepResult
from service.framing import fit_pixels
from service.stream import StreamState, process_frame

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
CONTENT = GOLDEN / "tiny_content.onnx"
WIDE, WIDE_SHAPE = (1242, 375), (96, 32)  # KITTI-like: 96 x round8(29.0) = 96x32
TALL, TALL_SHAPE = (640, 480), (96, 72)
EPS = 1e-5  # in the model's normalised outputs


@pytest.fixture(scope="module")
def content_model() -> Path:
    if not CONTENT.is_file():
        pytest.skip(f"{CONTENT} is absent (python -m model_export.golden)")
    return CONTENT


class ShapeReference:
    """The graph stepped by hand at one input shape (stretch for the frame's own shape, letterbox
    for another), state fed back; independent of the service's streams and batching."""

    def __init__(self, path: Path, shape: tuple[int, int]) -> None:
        self.session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        props = self.session.get_modelmeta().custom_metadata_map
        self.meta = ModelMetadata.from_json(props[METADATA_KEY])
        self.shape = shape
        width, height = shape
        self.state = [
            np.zeros((1, s.shape[0], height // 8, width // 8), np.float32) for s in self.meta.states
        ]

    def step(self, rgb: np.ndarray, letterbox: bool = False) -> Horizon:
        height, width = rgb.shape[:2]
        in_w, in_h = self.shape
        make = ImageFit.letterbox if letterbox else ImageFit.stretch
        fit = make(width, height, in_w, in_h)
        feeds: dict[str, Any] = {"image": fit_pixels(rgb, fit, self.meta.pad_value)[None]}
        feeds.update({s.input: v for s, v in zip(self.meta.states, self.state, strict=True)})
        names = ["omega", "theta", *(s.output for s in self.meta.states)]
        omega, theta, *state = self.session.run(names, feeds)
        self.state = list(state)
        net = Horizon.from_normalized(float(omega.item()), float(theta.item()), in_w, in_h)
        return fit.inverse(net)


def _tol(size: tuple[int, int]) -> float:
    return EPS * (size[1] + size[0] / 2)


def _truncated(png: bytes) -> bytes:
    """A PNG whose header (and so its size) is intact but whose pixels do not decode."""
    return png[:64]


def test_engine_runs_the_content_golden_at_each_shape(content_model: Path) -> None:
    with np.load(GOLDEN / "tiny_content.npz") as data:
        golden = {k: data[k] for k in data.files}
    with np.load(GOLDEN / "tiny_temporal.npz") as data:
        frames = data["frames"]  # (T, N, 48, 96, 3); the content frames derive from them exactly
    derived = {
        (96, 32): frames[:, :, 8:40],
        (48, 24): (
            (frames.astype(np.uint16).reshape(*frames.shape[:2], 24, 2, 48, 2, 3).sum((3, 5)) + 2)
            // 4
        ).astype(np.uint8),
    }
    engine = Engine(content_model)
    assert engine.content_shaped and engine.input_shape is not None
    assert engine.info()["metadata"]["input_shape"]["target"] == 96
    for width, height in (tuple(int(v) for v in s) for s in golden["shapes"]):
        tag = f"@{width}x{height}"
        states = [engine.zero_state((width, height))] * frames.shape[1]
        assert states[0][0].shape == (1, 4, height // 8, width // 8)
        for t, batch in enumerate(derived[(width, height)]):
            results = engine.run(list(batch), states)
            for n, result in enumerate(results):
                assert result.offset == pytest.approx(golden["omega" + tag][t, n], abs=EPS)
                assert result.slope == pytest.approx(golden["theta" + tag][t, n], abs=EPS)
                np.testing.assert_allclose(
                    result.state[0][0], golden["h_out_0" + tag][t, n], atol=EPS
                )
            states = [r.state for r in results]


def test_fixed_shape_models_are_unchanged(
    toy_models: dict[str, Path], client_factory: Callable[..., TestClient]
) -> None:
    engine = Engine(toy_models["temporal"])
    assert not engine.content_shaped and "input_shape" not in engine.info()["metadata"]
    assert engine.shape_for(1242, 375, (96, 32)) == engine.fixed_shape
    assert engine.fit_for(1242, 375, (96, 32)) == engine.fit_for(1242, 375)
    frames, _ = png_frames(2, 320, 240, seed=60)
    stream = StreamState("s", "t", engine.zero_state())
    estimates = [process_frame(engine, stream, f) for f in frames]
    assert stream.input_shape is None and all(e.input_size is None for e in estimates)
    client = client_factory("temporal")
    with client.websocket_connect("/v1/stream") as ws:
        ws.send_text(json.dumps({"type": "start"}))
        started = ws.receive_json()
        ws.send_bytes(service_models.encode(frames[0]))
        answer = ws.receive_json()
    assert "input_shape" not in started["model"]["metadata"]
    assert answer["type"] == "horizon" and "input_size" not in answer


def test_the_shape_is_committed_only_with_an_answer(content_model: Path) -> None:
    engine = Engine(content_model)
    with pytest.raises(ValueError, match="for_engine"):
        process_frame(
            engine, StreamState("s", "t", engine.zero_state()), np.zeros((8, 8, 3), np.uint8)
        )
    stream = StreamState.for_engine(engine, "s", "t")
    frames, _ = png_frames(2, *TALL, seed=61)
    prepared = engine.prepare(frames[0])
    assert prepared.input_size == TALL_SHAPE
    (result,) = engine.run([prepared.image], [stream.state_for(prepared.input_size)])
    broken = StepResult(result.offset, result.slope, (result.state[0] * np.nan, result.state[1]))
    with pytest.raises(GeometryError):
        stream.observe(0, prepared.fit, broken)
    assert stream.input_shape is None and stream.frames_processed == 0
    assert process_frame(engine, stream, frames[0]).input_size == TALL_SHAPE
    assert stream.input_shape == TALL_SHAPE
    assert stream.recurrent[0].shape == (1, 4, 9, 12)
    stream.reset()
    assert stream.input_shape is None


def test_two_streams_of_different_sizes_over_real_sockets(content_model: Path) -> None:
    """Real uvicorn, real websockets: two streams at their own shapes at once, each equal to the
    graph run by hand at its shape; a failed first frame chooses nothing; a later frame of
    another size is letterboxed; a bad frame leaves the state as it was; reset chooses again."""
    settings = make_settings(content_model, micro_batching=True, batch_wait_ms=5.0)
    wide, wide_png = png_frames(4, *WIDE, seed=62)
    tall, tall_png = png_frames(4, *TALL, seed=63)

    async def drive(url: str) -> tuple[dict[str, Any], list[dict[str, Any]], list[dict[str, Any]]]:
        async with connect(url, max_size=None) as a, connect(url, max_size=None) as b:
            await a.send(json.dumps({"type": "start", "smoothing": 1.0}))
            await b.send(json.dumps({"type": "start", "smoothing": 1.0}))
            started = json.loads(await a.recv())
            assert json.loads(await b.recv())["type"] == "started"
            out_a: list[dict[str, Any]] = []
            out_b: list[dict[str, Any]] = []
            # a: a tall frame that fails to decode (no shape), then wide frames, then a tall one
            # b: tall frames, a bad one between them, a reset, then a wide one
            script_a = [_truncated(tall_png[0]), *wide_png[:3], tall_png[1]]
            script_b: list[bytes | str] = [
                tall_png[0],
                tall_png[1],
                _truncated(tall_png[2]),
                tall_png[2],
                json.dumps({"type": "reset"}),
                wide_png[3],
            ]
            for step in range(max(len(script_a), len(script_b))):
                if step < len(script_a):
                    await a.send(script_a[step])
                if step < len(script_b):
                    await b.send(script_b[step])
                if step < len(script_a):
                    out_a.append(json.loads(await a.recv()))
                if step < len(script_b) and isinstance(script_b[step], bytes):
                    out_b.append(json.loads(await b.recv()))
            return started, out_a, out_b

    with running_server(create_app(settings), settings) as (base, _):
        started, out_a, out_b = asyncio.run(asyncio.wait_for(drive(ws_url(base)), 60))
    assert started["model"]["metadata"]["input_shape"]["mode"] == "width"
    assert out_a[0]["type"] == "error" and out_a[0]["code"] == "bad_image"
    ref_a = ShapeReference(content_model, WIDE_SHAPE)
    for answer, frame in zip(out_a[1:4], wide[:3], strict=True):
        assert answer["type"] == "horizon" and answer["input_size"] == list(WIDE_SHAPE)
        assert_line(answer["horizon"], ref_a.step(frame), tol=_tol(WIDE))
    letterboxed = out_a[4]
    assert letterboxed["image_size"] == list(TALL) and letterboxed["input_size"] == list(WIDE_SHAPE)
    assert_line(letterboxed["horizon"], ref_a.step(tall[1], letterbox=True), tol=_tol(TALL))

    ref_b = ShapeReference(content_model, TALL_SHAPE)
    first, second, bad, third, after_reset = out_b
    for answer, frame in zip((first, second, third), tall[:3], strict=True):
        assert answer["input_size"] == list(TALL_SHAPE)
        assert_line(answer["horizon"], ref_b.step(frame), tol=_tol(TALL))
    assert bad["type"] == "error" and bad["frame"] == 2
    assert after_reset["input_size"] == list(WIDE_SHAPE)  # chosen again, from a zero state
    assert_line(
        after_reset["horizon"],
        ShapeReference(content_model, WIDE_SHAPE).step(wide[3]),
        tol=_tol(WIDE),
    )


def test_rest_runs_each_image_at_its_own_shape(
    content_model: Path, toy_models: dict[str, Path]
) -> None:
    settings = make_settings(content_model)
    wide, wide_png = png_frames(1, *WIDE, seed=64)
    tall, tall_png = png_frames(1, *TALL, seed=65)
    headers = {"Content-Type": "image/png"}
    with running_server(create_app(settings), settings) as (base, _):
        answers = [
            httpx.post(base + "/v1/horizon", content=data, headers=headers, timeout=10).json()
            for data in (wide_png[0], tall_png[0], wide_png[0])
        ]
    for answer, frame, size, shape in zip(
        answers,
        (wide[0], tall[0], wide[0]),
        (WIDE, TALL, WIDE),
        (WIDE_SHAPE, TALL_SHAPE, WIDE_SHAPE),
        strict=True,
    ):
        assert answer["input_size"] == list(shape)
        assert_line(
            answer["horizon"], ShapeReference(content_model, shape).step(frame), tol=_tol(size)
        )
    fixed = make_settings(toy_models["temporal"])
    with running_server(create_app(fixed), fixed) as (base, _):
        plain = httpx.post(base + "/v1/horizon", content=tall_png[0], headers=headers, timeout=10)
    assert plain.status_code == 200 and "input_size" not in plain.json()


class RecordingEngine(Engine):
    """An engine that holds its first call until ``gate`` opens and records each call's shapes."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.gate = threading.Event()
        self.entered = threading.Event()
        self.calls: list[list[tuple[int, ...]]] = []

    def run(self, images: Any, states: Any) -> list[StepResult]:
        self.entered.set()
        if not self.gate.wait(10):
            raise TimeoutError("test gate never opened")
        self.calls.append([tuple(i.shape) for i in images])
        return super().run(images, states)


def test_micro_batches_never_mix_shapes(content_model: Path) -> None:
    engine = RecordingEngine(content_model)
    scheduler = InferenceScheduler(engine, micro_batching=True, max_batch_size=8)
    plain = Engine(content_model)
    rng = np.random.default_rng(66)
    shapes = [WIDE_SHAPE, TALL_SHAPE, WIDE_SHAPE, TALL_SHAPE, WIDE_SHAPE, (48, 24)]
    images = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for w, h in shapes]

    async def drive() -> list[StepResult]:
        blocker = asyncio.ensure_future(scheduler.step(images[0], engine.zero_state(WIDE_SHAPE)))
        await asyncio.to_thread(engine.entered.wait, 10)  # the worker holds the first frame
        rest = [
            asyncio.ensure_future(scheduler.step(image, engine.zero_state(shape)))
            for image, shape in zip(images[1:], shapes[1:], strict=True)
        ]
        while scheduler.queued < len(rest):
            await asyncio.sleep(0.005)
        engine.gate.set()
        return [await blocker, *await asyncio.gather(*rest)]

    try:
        results = asyncio.run(asyncio.wait_for(drive(), 30))
    finally:
        scheduler.stop()
    assert all(len(set(call)) == 1 for call in engine.calls)
    # after the held frame: the oldest waiting (tall) gathers both talls, then the two wides, ...
    assert [len(call) for call in engine.calls] == [1, 2, 2, 1]
    for result, image, shape in zip(results, images, shapes, strict=True):
        (alone,) = plain.run([image], [plain.zero_state(shape)])
        assert result.offset == pytest.approx(alone.offset, abs=1e-6)
        assert result.slope == pytest.approx(alone.slope, abs=1e-6)
    with pytest.raises(ValueError, match="one shape"):
        plain.run(images[:2], [plain.zero_state(WIDE_SHAPE), plain.zero_state(TALL_SHAPE)])


class GatedContentEngine(RecordingEngine):
    """:class:`RecordingEngine` whose gate holds only the first call."""

    def run(self, images: Any, states: Any) -> list[StepResult]:
        if self.calls:
            self.calls.append([tuple(i.shape) for i in images])
            return Engine.run(self, images, states)
        return super().run(images, states)


def test_a_frame_decoded_ahead_is_fitted_again_into_the_committed_shape(
    content_model: Path,
) -> None:
    """Drop policy ``none`` decodes the next frame while one runs: a wide frame decoded before the
    stream had a shape (stretched into its own 96x32) runs letterboxed into the 96x72 that the
    tall frame before it committed."""
    engine = GatedContentEngine(content_model)
    settings = make_settings(content_model, max_in_flight=4)
    tall, tall_png = png_frames(2, *TALL, seed=67)
    wide, wide_png = png_frames(1, *WIDE, seed=68)

    async def drive(url: str, context: Any) -> list[dict[str, Any]]:
        async with connect(url, max_size=None) as ws:
            await ws.send(json.dumps({"type": "start", "smoothing": 1.0, "drop_policy": "none"}))
            assert json.loads(await ws.recv())["type"] == "started"
            await ws.send(tall_png[1])  # held in the model
            await asyncio.to_thread(engine.entered.wait, 10)
            await ws.send(json.dumps({"type": "reset"}))
            await ws.send(tall_png[0])
            await ws.send(wide_png[0])
            (session,) = context.sessions
            while len(session.pipeline.waiting) < 3:  # reset, tall, wide all queued
                await asyncio.sleep(0.005)
            engine.gate.set()
            return [json.loads(await ws.recv()) for _ in range(3)]

    app = create_app(settings, engine=engine)
    with running_server(app, settings) as (base, server):
        context = server.config.app.state.context
        held, first, second = asyncio.run(asyncio.wait_for(drive(ws_url(base), context), 30))
    assert held["input_size"] == first["input_size"] == list(TALL_SHAPE)
    assert second["image_size"] == list(WIDE) and second["input_size"] == list(TALL_SHAPE)
    reference = ShapeReference(content_model, TALL_SHAPE)
    assert_line(first["horizon"], reference.step(tall[0]), tol=_tol(TALL))
    assert_line(second["horizon"], reference.step(wide[0], letterbox=True), tol=_tol(WIDE))


def test_the_shape_queue_keeps_order_and_stops_at_a_sentinel() -> None:
    def request(width: int, height: int) -> Any:
        return _Request(np.zeros((height, width, 3), np.uint8), (), None, None)  # type: ignore[arg-type]

    queue = ShapeQueue()
    wide, tall, wide_late = request(*WIDE_SHAPE), request(*TALL_SHAPE), request(*WIDE_SHAPE)
    for item in (wide, tall, None, wide_late):
        queue.put(item)
    assert queue.get() is wide
    now = time.perf_counter()
    assert queue.get_matching((32, 96, 3), now) is None  # not past the stop sentinel
    assert queue.get_matching((72, 96, 3), now) is tall
    assert queue.qsize() == 2 and queue.get() is None and queue.get() is wide_late
    assert queue.empty()


def _write_sequence(root: Path, name: str, frames: list[np.ndarray]) -> None:
    """``frames`` (RGB) as one labelled sequence: horizons at a roll and pitch that change."""
    from horizon.data.labels import FrameLabel, write_labels

    folder = root / name
    folder.mkdir(parents=True)
    labels = []
    for t, rgb in enumerate(frames):
        height, width = rgb.shape[:2]
        k = Intrinsics(0.8 * width, 0.8 * width, width / 2.0, height / 2.0)
        pose = Pose(1.0 * t, 2.0 - t)
        image = f"{t:03d}.png"
        cv2.imwrite(str(folder / image), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        labels.append(
            FrameLabel.from_geometry(
                image,
                horizon_from_pose(pose, k, width, height),
                k,
                -pose.up(),
                sequence=name,
                frame=t,
                source="test",
            )
        )
    write_labels(folder, labels)


def test_evaluate_runs_a_content_shaped_model_as_a_stream_does(
    content_model: Path, tmp_path: Path
) -> None:
    # `horizon evaluate` needs the training stack; the serve-only runtime test has none.
    pytest.importorskip("torch")
    from horizon.evaluation import _predict_model
    from horizon.predictors import load_predictor

    # Frames the fit shrinks by less than 2 (the service then resamples once, as evaluate does):
    # a 4:3 sequence (96x72) and a KITTI-like one (96x32), four frames each.
    sizes = {"tall": ((160, 120), (96, 72)), "wide": ((150, 45), (96, 32))}
    streamed: dict[str, list[Horizon]] = {}
    for seed, (name, ((width, height), shape)) in enumerate(sizes.items()):
        frames, _ = png_frames(4, width, height, seed=70 + seed)
        _write_sequence(tmp_path, name, frames)
        engine = Engine(content_model)
        stream = StreamState.for_engine(engine, name, "t")
        estimates = [process_frame(engine, stream, f) for f in frames]
        assert {e.input_size for e in estimates} == {shape}
        streamed[name] = [e.raw for e in estimates]

    predictor = load_predictor(content_model)
    assert predictor.input_shape is not None
    raw, _, _ = _predict_model(predictor, str(tmp_path), None)
    for key, lines in raw.horizons.items():
        name = key.split("@")[0]
        for got, want in zip(lines, streamed[name], strict=True):
            assert got.y_left == pytest.approx(want.y_left, abs=1e-3)
            assert got.y_right == pytest.approx(want.y_right, abs=1e-3)

    # Scored letterboxed at the metadata's reference size (what evaluate did before), the 4:3
    # sequence's lines are not the stream's.
    predictor.input_shape = None
    boxed, _, _ = _predict_model(predictor, str(tmp_path), None)
    tall = next(lines for key, lines in boxed.horizons.items() if key.startswith("tall@"))
    assert (
        max(abs(got.y_left - want.y_left) for got, want in zip(tall, streamed["tall"], strict=True))
        > 0.01
    )
