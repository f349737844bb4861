"""Cross-stream micro-batching on vs off, side by side in one run: throughput and step latency.

Usage: .venv/bin/python bench/service.py [--model models/default.onnx] [--streams 1 2 4 8]
       [--frames 30] [--rounds 3] [--wait-ms 0 2] [--frame-size 1242x375 [1920x1080 ...]]
       .venv/bin/python bench/service.py --e2e .jpg [--frames 50]   (one stream through uvicorn)

K streams run closed-loop through the service's InferenceScheduler (each sends its next frame when
the previous answer arrives, as a stream must: its next step needs its state). "off" runs one frame
per model call; "on" gathers the frames queued by other streams into one call (batch_wait_ms after
the first). Rounds alternate off/on so drift on a shared machine hits both. Decoding and fitting are
left out: they cost the same either way.

Each stream runs at the input shape the service serves its frames at (``--frame-size``, KITTI's
1242x375 by default; :meth:`Engine.shape_for`) from a zero state of that shape
(:meth:`Engine.zero_state`): a fixed-shape model's input size whatever the frames, a content-shaped
model's choice for the frame's aspect. With several ``--frame-size`` the streams take them in turn,
so a content-shaped model's streams run at several shapes and a micro-batch holds one shape only.

Without ``--model`` (or when models/default.onnx is absent) it builds a torch-free proxy of the
default's shapes (naive_effnet and tchl_effnet alike: 448x224 input, stride-32 128-channel map,
two ConvLSTM(128) on 14x7) with onnx.helper: five strided 3x3 convs and two ConvLSTM-shaped 3x3
convs, ~1.1 GFLOP per frame.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import tempfile
import time
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path and its name would shadow the
# ``service`` package.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402
import onnx  # noqa: E402
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from horizon.model_metadata import METADATA_KEY, ModelMetadata, state_specs  # noqa: E402
from service.batching import InferenceScheduler  # noqa: E402
from service.engine import Engine  # noqa: E402

WIDTH, HEIGHT, HIDDEN = 448, 224, 128


def proxy_model(path: Path) -> Path:
    """A ConvLSTM-shaped stand-in for the default model (random weights, dynamic batch)."""
    rng = np.random.default_rng(0)
    nodes: list[onnx.NodeProto] = []
    inits: list[onnx.TensorProto] = []

    def const(name: str, value: np.ndarray) -> str:
        inits.append(numpy_helper.from_array(value.astype(np.float32), name))
        return name

    def conv(x: str, cin: int, cout: int, stride: int, name: str) -> str:
        w = const(f"{name}_w", rng.normal(0, (2.0 / (9 * cin)) ** 0.5, (cout, cin, 3, 3)))
        b = const(f"{name}_b", np.zeros(cout))
        nodes.append(
            helper.make_node("Conv", [x, w, b], [name], pads=[1, 1, 1, 1], strides=[stride, stride])
        )
        return name

    def relu(x: str) -> str:
        nodes.append(helper.make_node("Relu", [x], [f"{x}_r"]))
        return f"{x}_r"

    nodes.append(helper.make_node("Cast", ["image"], ["x_f"], to=TensorProto.FLOAT))
    nodes.append(helper.make_node("Transpose", ["x_f"], ["x_t"], perm=[0, 3, 1, 2]))
    nodes.append(helper.make_node("Sub", ["x_t", const("mean", np.array(127.0))], ["x_c"]))
    nodes.append(helper.make_node("Mul", ["x_c", const("scale", np.array(1 / 128))], ["x_n"]))
    x = "x_n"
    for index, (cin, cout) in enumerate([(3, 32), (32, 64), (64, 128), (128, 128), (128, HIDDEN)]):
        x = relu(conv(x, cin, cout, 2, f"c{index}"))
    for layer in range(2):
        h_in, c_in = f"h_in_{layer}", f"c_in_{layer}"
        nodes.append(helper.make_node("Concat", [x, h_in], [f"xh{layer}"], axis=1))
        gates = conv(f"xh{layer}", 2 * HIDDEN, 4 * HIDDEN, 1, f"g{layer}")
        parts = [f"g{layer}_{k}" for k in "ifog"]
        nodes.append(helper.make_node("Split", [gates], parts, axis=1, num_outputs=4))
        for k in "ifo":
            nodes.append(helper.make_node("Sigmoid", [f"g{layer}_{k}"], [f"s{layer}_{k}"]))
        nodes.append(helper.make_node("Tanh", [f"g{layer}_g"], [f"t{layer}_g"]))
        nodes.append(helper.make_node("Mul", [f"s{layer}_f", c_in], [f"fc{layer}"]))
        nodes.append(helper.make_node("Mul", [f"s{layer}_i", f"t{layer}_g"], [f"ig{layer}"]))
        nodes.append(helper.make_node("Add", [f"fc{layer}", f"ig{layer}"], [f"c_out_{layer}"]))
        nodes.append(helper.make_node("Tanh", [f"c_out_{layer}"], [f"tc{layer}"]))
        nodes.append(helper.make_node("Mul", [f"s{layer}_o", f"tc{layer}"], [f"h_out_{layer}"]))
        x = f"h_out_{layer}"
    nodes.append(helper.make_node("GlobalAveragePool", [x], ["pool"]))
    nodes.append(helper.make_node("Flatten", ["pool"], ["flat"]))
    head = const("head", rng.normal(0, 0.01, (HIDDEN, 2)))
    nodes.append(helper.make_node("MatMul", ["flat", head], ["out"]))
    nodes.append(helper.make_node("Split", ["out"], ["o0", "o1"], axis=1, num_outputs=2))
    shape = helper.make_tensor("flat_shape", TensorProto.INT64, [1], [-1])
    inits.append(shape)
    nodes.append(helper.make_node("Reshape", ["o0", "flat_shape"], ["omega"]))
    nodes.append(helper.make_node("Reshape", ["o1", "flat_shape"], ["theta"]))
    state_shape = (HIDDEN, HEIGHT // 32, WIDTH // 32)
    states = state_specs([state_shape] * 4)
    inputs = [helper.make_tensor_value_info("image", TensorProto.UINT8, ["N", HEIGHT, WIDTH, 3])]
    inputs += [
        helper.make_tensor_value_info(s.input, TensorProto.FLOAT, ["N", *state_shape])
        for s in states
    ]
    outputs = [
        helper.make_tensor_value_info("omega", TensorProto.FLOAT, ["N"]),
        helper.make_tensor_value_info("theta", TensorProto.FLOAT, ["N"]),
    ] + [
        helper.make_tensor_value_info(s.output, TensorProto.FLOAT, ["N", *state_shape])
        for s in states
    ]
    graph = helper.make_graph(nodes, "proxy", inputs, outputs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 10
    meta = ModelMetadata(
        preset="bench-proxy",
        input_width=WIDTH,
        input_height=HEIGHT,
        fit="letterbox",
        states=tuple(states),
    )
    helper.set_model_props(model, {METADATA_KEY: meta.to_json()})
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


Shape = tuple[int, int]


def parse_size(text: str) -> Shape:
    """``"1242x375"`` -> ``(1242, 375)`` (width, height)."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: give WIDTHxHEIGHT, e.g. 1242x375") from exc
    if width < 1 or height < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: sides must be positive")
    return width, height


def served_shapes(engine: Engine, frame_sizes: list[Shape]) -> list[Shape]:
    """The input ``(width, height)`` each frame size is served at (:meth:`Engine.shape_for`)."""
    return [engine.shape_for(*size) for size in frame_sizes]


async def _closed_loop(
    scheduler: InferenceScheduler, engine: Engine, streams: int, frames: int, shapes: list[Shape]
) -> tuple[float, list[float]]:
    rng = np.random.default_rng(1)
    latencies: list[float] = []

    async def one_stream(shape: Shape) -> None:
        width, height = shape
        image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        state = engine.zero_state(shape)
        for _ in range(frames):
            start = time.perf_counter()
            result = await scheduler.step(image, state)
            latencies.append((time.perf_counter() - start) * 1e3)
            state = result.state

    start = time.perf_counter()
    await asyncio.gather(*(one_stream(shapes[i % len(shapes)]) for i in range(streams)))
    elapsed = time.perf_counter() - start
    return streams * frames / elapsed, latencies


def measure(
    engine: Engine,
    streams: int,
    frames: int,
    batching: bool,
    wait_ms: float,
    shapes: list[Shape] | None = None,
) -> tuple[float, list[float], list[int]]:
    """Closed-loop throughput (frames/s), step latencies (ms) and micro-batch sizes of ``streams``
    streams; stream ``i`` runs at ``shapes[i % len(shapes)]`` (default: the model's fixed size)."""
    sizes: list[int] = []
    scheduler = InferenceScheduler(
        engine,
        micro_batching=batching,
        max_batch_size=max(streams, 1),
        batch_wait_ms=wait_ms,
        observer=lambda size, _: sizes.append(size),
    )
    try:
        fps, latencies = asyncio.run(
            _closed_loop(scheduler, engine, streams, frames, shapes or [engine.fixed_shape])
        )
    finally:
        scheduler.stop()
    return fps, latencies, sizes


def end_to_end(model: Path, frames: int, ext: str, frame_size: Shape = (1242, 375)) -> None:
    """One stream through a real uvicorn on loopback: JPEG/PNG frames of ``frame_size`` in,
    horizon JSON out; the bare model steps run at the shape the service serves them at."""
    import json
    import socket
    import threading

    import cv2
    from websockets.asyncio.client import connect

    from service.app import create_app
    from service.cli import DrainingServer, uvicorn_config
    from service.settings import Settings

    rng = np.random.default_rng(2)
    small = rng.integers(0, 256, (12, 40, 3), dtype=np.uint8)
    image = cv2.resize(small, frame_size, interpolation=cv2.INTER_LINEAR)
    ok, buffer = cv2.imencode(ext, image)
    assert ok
    data = buffer.tobytes()
    settings = Settings(model=model, log_level="warning")
    app = create_app(settings)
    engine = app.state.context.engine
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = DrainingServer(uvicorn_config(app, settings, port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.02)

    shape = engine.shape_for(*frame_size)
    steps_before = []
    state = engine.zero_state(shape)
    rgb = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    for _ in range(frames):
        fitted = engine.prepare(rgb, shape=shape)
        start = time.perf_counter()
        (result,) = engine.run([fitted.image], [state])
        steps_before.append((time.perf_counter() - start) * 1e3)
        state = result.state

    async def run() -> tuple[list[float], list[float]]:
        round_trips, server_side = [], []
        async with connect(f"ws://127.0.0.1:{port}/v1/stream", max_size=None) as ws:
            await ws.send(json.dumps({"type": "start"}))
            await ws.recv()
            for index in range(frames + 5):
                start = time.perf_counter()
                await ws.send(data)
                answer = json.loads(await ws.recv())
                if index >= 5:
                    round_trips.append((time.perf_counter() - start) * 1e3)
                    server_side.append(answer["latency_ms"])
        return round_trips, server_side

    try:
        round_trips, server_side = asyncio.run(run())
    finally:
        server.should_exit = True
        thread.join(10)
    prepared = engine.prepare(rgb, shape=shape)
    steps = []
    state = engine.zero_state(shape)
    for _ in range(frames):
        start = time.perf_counter()
        (result,) = engine.run([prepared.image], [state])
        steps.append((time.perf_counter() - start) * 1e3)
        state = result.state
    print(
        f"end to end, one stream, {frame_size[0]}x{frame_size[1]} {ext[1:]} "
        f"({len(data) / 1024:.0f} KiB) served at {shape[0]}x{shape[1]}, {frames} frames: "
        f"round trip p50 {statistics.median(round_trips):.1f} ms "
        f"(server latency_ms p50 {statistics.median(server_side):.1f}); "
        f"bare model step p50 before {statistics.median(steps_before):.1f} ms, "
        f"after {statistics.median(steps):.1f} ms"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, default=Path("models/default.onnx"))
    parser.add_argument("--streams", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--frames", type=int, default=30, help="frames per stream per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--wait-ms", type=float, nargs="+", default=[0.0, 2.0])
    parser.add_argument("--threads", type=int, default=0, help="onnxruntime intra-op threads")
    parser.add_argument(
        "--frame-size",
        type=parse_size,
        nargs="+",
        default=[(1242, 375)],
        metavar="WxH",
        help="the streams' frame sizes, taken in turn (default 1242x375); a content-shaped model "
        "serves each at its own shape; --e2e uses the first",
    )
    parser.add_argument(
        "--e2e", choices=[".jpg", ".png"], help="instead: one stream end to end through uvicorn"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        model = args.model if args.model.is_file() else proxy_model(Path(tmp) / "proxy.onnx")
        if args.e2e:
            end_to_end(model, args.frames, args.e2e, args.frame_size[0])
            return
        engine = Engine(model, intra_op_threads=args.threads)
        shapes = served_shapes(engine, args.frame_size)
        served = ", ".join(
            f"{w}x{h} -> {sw}x{sh}"
            for (w, h), (sw, sh) in zip(args.frame_size, shapes, strict=True)
        )
        kind = "content-shaped" if engine.content_shaped else "fixed"
        print(
            f"model: {model.name} ({engine.metadata.preset}, {kind}; frames served at {served}), "
            f"intra-op threads {args.threads or 'default'}, {args.rounds} rounds x "
            f"{args.frames} frames per stream"
        )
        for shape in dict.fromkeys(shapes):  # warm up every shape
            measure(engine, 1, 5, False, 0.0, [shape])
        modes = [("off", False, 0.0)] + [(f"on, wait {w:g} ms", True, w) for w in args.wait_ms]
        print("| streams | micro-batching | frames/s | step p50 ms | step p95 ms | mean batch |")
        print("|---|---|---|---|---|---|")
        for streams in args.streams:
            results: dict[str, tuple[list[float], list[float], list[int]]] = {
                name: ([], [], []) for name, _, _ in modes
            }
            for _ in range(args.rounds):
                for name, batching, wait in modes:
                    fps, latencies, sizes = measure(
                        engine, streams, args.frames, batching, wait, shapes
                    )
                    results[name][0].append(fps)
                    results[name][1].extend(latencies)
                    results[name][2].extend(sizes)
            for name, _, _ in modes:
                fps_list, latencies, sizes = results[name]
                q = np.percentile(latencies, [50, 95])
                print(
                    f"| {streams} | {name} | {statistics.median(fps_list):.1f} | {q[0]:.1f} | "
                    f"{q[1]:.1f} | {statistics.mean(sizes):.2f} |"
                )


if __name__ == "__main__":
    main()
