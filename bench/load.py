"""Fleet load: N websocket streams x R Hz, open loop, against a real ``horizon serve``.

Usage (from the repository root; each case takes ``--seconds`` plus a few seconds)::

    .venv/bin/python bench/load.py --model models/default.onnx --streams 1 4 8 16 --rate 10 \\
        --seconds 20 --json runs/load/fp32.json --png runs/load/fp32.png
    .venv/bin/python bench/load.py --url ws://HOST:PORT/v1/stream ...   (a server already running)

Each stream sends frame k at ``t0 + phase + k / R`` whatever the answers (open loop, like a
dashcam), with ``drop_policy`` ``latest`` by default; it counts every frame's one answer
(``horizon``, ``dropped`` or ``error``) and the latency from just before the send to the answer.
Frames: the KITTI raw drive 0005 frames (1242x375) under ``../shared/data`` re-encoded as JPEG
(quality 90), or synthetic sky/road frames of the same size when that folder is absent.

Per case it reports answered/dropped/error counts, latency p50/p95/p99, the server's CPU seconds
per answered frame (``/proc/PID/stat`` of the server it started, or ``--pid``), the server's RSS
over time, the client's own CPU, and the load average. In the same run, before and after the
cases, it times the engine alone (:class:`service.engine.Engine`, the server's thread settings, in
this process while the server is idle) at batch 1, 2, 4 and 8 and keeps the best frames/s, so every
throughput is also a ratio to the engine measured beside it on the same loaded machine. Two such
figures: *best* (batch / the fastest call: the engine's burst rate, the issue's yardstick) and
*sustained* (frames / wall time over all the back-to-back calls of the window: the rate the engine
alone keeps up). The best can exceed what the cores sustain: its CPU per frame (a mean) times its
frames/s can be more than the cores.

For a content-shaped model (``horizon export --content-shaped``) the engine is timed at the shape
the model serves the benchmark's frames at (its ``input_shape`` rule applied to the frame size,
e.g. 448x128 for KITTI's 1242x375), with the state at that shape, not at the 448x224 reference;
``served_shape`` in the JSON says which.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import platform
import random
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
# Run as a script, this file's folder comes first on sys.path; the checkout must be importable.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from service.engine import Engine  # noqa: E402
from service.process import ServiceProcess  # noqa: E402

KITTI_FRAMES = (
    REPO.parent / "shared/data/kitti_raw/2011_09_26/2011_09_26_drive_0005_sync/image_02/data"
)
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


# -- frames ------------------------------------------------------------------------------------------
def synthetic_frames(count: int, width: int = 1242, height: int = 375) -> list[np.ndarray]:
    """Sky/road frames with texture and a tilting horizon (BGR), the size of KITTI's."""
    rng = np.random.default_rng(0)
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
    frames = []
    for index in range(count):
        tilt = 0.05 * np.sin(index / 7.0)
        split = height * (0.45 + 0.03 * np.cos(index / 5.0)) + tilt * (xs - width / 2)
        sky = np.stack([230 - 0.2 * ys, 190 - 0.1 * ys, 140 + 0 * ys], axis=-1)
        road = np.stack([80 + 0.1 * ys, 85 + 0.1 * ys, 90 + 0.1 * ys], axis=-1)
        image = np.where((ys < split)[..., None], sky, road)
        image += rng.normal(0, 12, image.shape)
        frames.append(np.clip(image, 0, 255).astype(np.uint8))
    return frames


def load_frames(count: int, quality: int) -> tuple[list[bytes], str]:
    """JPEG-encoded frames and where they came from."""
    paths = sorted(KITTI_FRAMES.glob("*.png"))[:count] if KITTI_FRAMES.is_dir() else []
    images: list[np.ndarray] = []
    if paths:
        for path in paths:
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is None:
                raise RuntimeError(f"{path}: cannot read the frame")
            images.append(np.asarray(image))
        source = f"KITTI raw 2011_09_26 drive 0005 image_02, {len(images)} frames"
    else:
        images = synthetic_frames(count)
        source = f"synthetic sky/road, {len(images)} frames ({KITTI_FRAMES} absent)"
    encoded = []
    for image in images:
        ok, buffer = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        encoded.append(buffer.tobytes())
    height, width = images[0].shape[:2]
    mean_kib = statistics.mean(len(e) for e in encoded) / 1024
    return encoded, f"{source}, {width}x{height} JPEG q{quality}, mean {mean_kib:.0f} KiB"


def frame_size(encoded: bytes) -> tuple[int, int]:
    """``(width, height)`` of an encoded frame."""
    image = cv2.imdecode(np.frombuffer(encoded, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise RuntimeError("a benchmark frame does not decode")
    return int(image.shape[1]), int(image.shape[0])


# -- the engine alone --------------------------------------------------------------------------------
def engine_best(
    model: Path,
    threads: int,
    batches: tuple[int, ...] = (1, 2, 4, 8),
    seconds: float = 1.5,
    engine: Engine | None = None,
    paced_calls: int = 0,
    frame: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Frames/s of :class:`Engine` alone at each batch size (best call of each; best batch wins).

    Also the CPU milliseconds this process spent per frame (all onnxruntime threads), the figure
    to hold the server's CPU per answered frame against, and, with ``paced_calls``, batch-1 calls
    100 ms apart as a 10 Hz stream makes them (threads asleep and caches cold in between).
    ``frame`` is the benchmark frames' ``(width, height)``: a content-shaped model is timed at the
    shape it serves them at (:meth:`Engine.shape_for`), with its state at that shape.
    """
    engine = engine or Engine(model, intra_op_threads=threads)
    meta = engine.metadata
    # A content-shaped model serves the frames at their own chosen shape (Engine.shape_for).
    shape = engine.shape_for(*frame) if frame else (meta.input_width, meta.input_height)
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (shape[1], shape[0], 3), dtype=np.uint8)
    per_batch: dict[str, dict[str, float]] = {}
    for batch in batches:
        states = [engine.zero_state(shape) for _ in range(batch)]
        images = [image] * batch
        engine.run(images, states)  # warm up
        times: list[float] = []
        cpu_start = time.process_time()
        deadline = time.perf_counter() + seconds
        while time.perf_counter() < deadline or len(times) < 3:
            start = time.perf_counter()
            results = engine.run(images, states)
            times.append(time.perf_counter() - start)
            states = [r.state for r in results]
        cpu = time.process_time() - cpu_start
        best, median = min(times), statistics.median(times)
        per_batch[str(batch)] = {
            "ms_per_call_best": best * 1e3,
            "ms_per_frame_best": best * 1e3 / batch,
            "ms_per_frame_median": median * 1e3 / batch,
            "fps_best": batch / best,
            "fps_median": batch / median,
            "fps_sustained": batch * len(times) / sum(times),
            "cpu_ms_per_frame": cpu * 1e3 / (batch * len(times)),
        }
    # A stream at 10 Hz calls the model every 100 ms, not back to back: time that too.
    states = [engine.zero_state(shape)]
    paced: list[float] = []
    for _ in range(paced_calls):
        time.sleep(0.1)
        start = time.perf_counter()
        results = engine.run([image], states)
        paced.append(time.perf_counter() - start)
        states = [results[0].state]
    best_batch = max(per_batch, key=lambda b: per_batch[b]["fps_best"])
    sustained_batch = max(per_batch, key=lambda b: per_batch[b]["fps_sustained"])
    return {
        "served_shape": list(shape),
        "paced_batch1_ms_median": statistics.median(paced) * 1e3 if paced else None,
        "paced_batch1_ms_best": min(paced) * 1e3 if paced else None,
        "per_batch": per_batch,
        "best_batch": int(best_batch),
        "best_fps": per_batch[best_batch]["fps_best"],
        "sustained_batch": int(sustained_batch),
        "sustained_fps": per_batch[sustained_batch]["fps_sustained"],
        "batch1_ms": per_batch["1"]["ms_per_frame_best"],
        "cpu_ms_per_frame_best_batch": per_batch[best_batch]["cpu_ms_per_frame"],
        "load_average": os.getloadavg(),
    }


def server_counters(url: str) -> dict[str, float]:
    """Batch-size and model-call sums from the server's ``/metrics``."""
    import urllib.request

    http = url.replace("ws://", "http://").replace("wss://", "https://").rsplit("/v1/", 1)[0]
    with urllib.request.urlopen(http + "/metrics", timeout=10) as response:
        text = response.read().decode()
    wanted = (
        "horizon_batch_size_sum",
        "horizon_batch_size_count",
        "horizon_inference_seconds_sum",
        "horizon_inference_seconds_count",
    )
    values: dict[str, float] = {}
    for line in text.splitlines():
        name, _, value = line.partition(" ")
        if name in wanted:
            values[name] = float(value)
    return values


# -- the server process ------------------------------------------------------------------------------
def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (all its threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


# -- one case ----------------------------------------------------------------------------------------
@dataclass
class StreamLog:
    sent_at: dict[int, float] = field(default_factory=dict)
    latencies_ms: list[float] = field(default_factory=list)
    answer_times: list[float] = field(default_factory=list)  # seconds since the case started
    answered: int = 0
    dropped: int = 0
    errors: int = 0
    error_codes: dict[str, int] = field(default_factory=dict)
    closed_with: int | None = None
    server_parts_ms: dict[str, float] = field(default_factory=dict)  # sums of timings_ms


async def run_stream(
    url: str,
    frames: list[bytes],
    rate_hz: float,
    seconds: float,
    start_at: float,
    case_start: float,
    drop_policy: str,
    log: StreamLog,
) -> None:
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    async with connect(url, max_size=None, compression=None, open_timeout=30) as ws:
        await ws.send(json.dumps({"type": "start", "drop_policy": drop_policy}))
        started = json.loads(await ws.recv())
        if started.get("type") != "started":
            raise RuntimeError(f"stream refused: {started}")
        count = int(seconds * rate_hz)
        done = asyncio.Event()

        async def reader() -> None:
            try:
                async for text in ws:
                    now = time.perf_counter()
                    message = json.loads(text)
                    kind = message.get("type")
                    frame = message.get("frame")
                    if kind == "stopped":
                        break
                    if frame is None:
                        continue
                    sent = log.sent_at.pop(frame, None)
                    if kind == "horizon":
                        log.answered += 1
                        for part, value in (message.get("timings_ms") or {}).items():
                            log.server_parts_ms[part] = log.server_parts_ms.get(part, 0.0) + value
                        if sent is not None:
                            log.latencies_ms.append((now - sent) * 1e3)
                            log.answer_times.append(now - case_start)
                    elif kind == "dropped":
                        log.dropped += 1
                    elif kind == "error":
                        log.errors += 1
                        code = str(message.get("code"))
                        log.error_codes[code] = log.error_codes.get(code, 0) + 1
            except ConnectionClosed as closed:
                log.closed_with = closed.rcvd.code if closed.rcvd else None
            finally:
                done.set()

        reading = asyncio.create_task(reader())
        loop = asyncio.get_running_loop()
        for index in range(count):
            delay = start_at + index / rate_hz - time.perf_counter()
            if delay > 0:
                await asyncio.sleep(delay)
            log.sent_at[index] = time.perf_counter()
            await ws.send(frames[index % len(frames)])
        await ws.send(json.dumps({"type": "stop"}))
        try:
            await asyncio.wait_for(done.wait(), timeout=30)
        except TimeoutError:
            reading.cancel()
        del loop


def percentiles(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p95": None, "p99": None, "max": None}
    q = np.percentile(values, [50, 95, 99])
    return {"p50": float(q[0]), "p95": float(q[1]), "p99": float(q[2]), "max": float(max(values))}


async def run_case(
    url: str,
    frames: list[bytes],
    streams: int,
    rate_hz: float,
    seconds: float,
    drop_policy: str,
    pid: int | None,
) -> dict[str, Any]:
    logs = [StreamLog() for _ in range(streams)]
    rss: list[tuple[float, float]] = []
    case_start = time.perf_counter()
    rng = random.Random(streams)
    # Streams start spread over one frame interval, as independent cameras would.
    starts = [case_start + 1.0 + rng.random() / rate_hz for _ in range(streams)]
    load_before = os.getloadavg()
    server_cpu_before = cpu_seconds(pid) if pid else None
    client_cpu_before = time.process_time()
    sampling = True

    async def sample_rss() -> None:
        while sampling and pid:
            rss.append((time.perf_counter() - case_start, rss_mib(pid)))
            await asyncio.sleep(0.5)

    counters_before = server_counters(url)
    sampler = asyncio.create_task(sample_rss())
    await asyncio.gather(
        *(
            run_stream(url, frames, rate_hz, seconds, start, case_start, drop_policy, log)
            for start, log in zip(starts, logs, strict=True)
        )
    )
    elapsed = time.perf_counter() - case_start
    sampling = False
    await sampler
    server_cpu = cpu_seconds(pid) - server_cpu_before if pid and server_cpu_before else None
    client_cpu = time.process_time() - client_cpu_before
    counters = server_counters(url)
    calls = counters["horizon_batch_size_count"] - counters_before["horizon_batch_size_count"]
    batched = counters["horizon_batch_size_sum"] - counters_before["horizon_batch_size_sum"]
    model_s = (
        counters["horizon_inference_seconds_sum"] - counters_before["horizon_inference_seconds_sum"]
    )
    latencies = [v for log in logs for v in log.latencies_ms]
    answered = sum(log.answered for log in logs)
    dropped = sum(log.dropped for log in logs)
    errors = sum(log.errors for log in logs)
    sent = streams * int(seconds * rate_hz)
    codes: dict[str, int] = {}
    for log in logs:
        for code, n in log.error_codes.items():
            codes[code] = codes.get(code, 0) + n
    parts: dict[str, float] = {}
    for log in logs:
        for part, total in log.server_parts_ms.items():
            parts[part] = parts.get(part, 0.0) + total
    answer_times = sorted(t for log in logs for t in log.answer_times)
    # Throughput over the sending window (answers between the first second and the last send).
    window = [t for t in answer_times if 1.0 + 1.0 <= t <= 1.0 + seconds]
    fps = len(window) / max(seconds - 1.0, 1e-9) if window else 0.0
    return {
        "streams": streams,
        "rate_hz": rate_hz,
        "seconds": seconds,
        "drop_policy": drop_policy,
        "sent": sent,
        "answered": answered,
        "dropped": dropped,
        "errors": errors,
        "error_codes": codes,
        "unanswered": sent - answered - dropped - errors,
        "dropped_fraction": dropped / sent if sent else 0.0,
        "answered_fps": fps,
        "latency_ms": percentiles(latencies),
        "mean_latency_ms": statistics.mean(latencies) if latencies else None,
        "server_parts_mean_ms": {k: v / answered for k, v in parts.items()} if answered else {},
        "server_cpu_s_per_answered": server_cpu / answered if server_cpu and answered else None,
        "server_cpu_cores": server_cpu / elapsed if server_cpu else None,
        "client_cpu_cores": client_cpu / elapsed,
        "model_calls": calls,
        "mean_batch": batched / calls if calls else None,
        "model_ms_per_call": 1e3 * model_s / calls if calls else None,
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "rss_mib": rss,
        "latency_series": [
            (round(t, 3), round(v, 2))
            for log in logs
            for t, v in zip(log.answer_times, log.latencies_ms, strict=True)
        ],
    }


# -- report ------------------------------------------------------------------------------------------
def table(results: dict[str, Any]) -> str:
    """The markdown table of a run (one row per variant and stream count)."""

    def number(value: float | None, digits: int = 1) -> str:
        return "-" if value is None else f"{value:.{digits}f}"

    rows = [
        "| variant | streams x Hz | answered frames/s | x engine beside | x engine sustained | "
        "dropped | errors | latency p50 / p95 / p99 ms | server CPU ms/frame | "
        "engine CPU ms/frame | mean batch | load avg |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for case in results["cases"]:
        lat = case["latency_ms"]
        beside = case.get("engine_beside") or {}
        cpu = case["server_cpu_s_per_answered"]
        lat_text = f"{lat['p50']:.0f} / {lat['p95']:.0f} / {lat['p99']:.0f}" if lat["p50"] else "-"
        rows.append(
            f"| {case['variant'] or '-'} | {case['streams']} x {case['rate_hz']:g} | "
            f"{case['answered_fps']:.1f} | {number(case.get('x_engine_beside'), 2)} "
            f"(of {number(beside.get('best_fps'), 0)}) | "
            f"{number(case.get('x_engine_sustained'), 2)} "
            f"(of {number(beside.get('sustained_fps'), 0)}) | "
            f"{case['dropped']} of {case['sent']} ({100 * case['dropped_fraction']:.1f} %) | "
            f"{case['errors']} | {lat_text} | {number(cpu * 1e3 if cpu else None)} | "
            f"{number(beside.get('cpu_ms_per_frame_best_batch'))} | "
            f"{number(case['mean_batch'], 2)} | {case['load_average_before'][0]:.1f} |"
        )
    return "\n".join(rows)


def plot(results: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = results["cases"]
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for case in cases:
        series = case["latency_series"]
        if series:
            t, v = zip(*series, strict=True)
            name = f"{case['variant']}: " if case["variant"] else ""
            label = f"{name}{case['streams']} x {case['rate_hz']:g} Hz"
            top.scatter(t, v, s=3, alpha=0.5, label=label)
        if case["rss_mib"]:
            t, v = zip(*case["rss_mib"], strict=True)
            bottom.plot(t, v, label=f"{case['variant']} {case['streams']} streams".strip())
    top.set_ylabel("latency send -> answer (ms)")
    top.set_yscale("log")
    top.legend(markerscale=4, fontsize=8)
    top.grid(alpha=0.3)
    bottom.set_ylabel("server RSS (MiB)")
    bottom.set_xlabel("seconds since the case started")
    bottom.legend(fontsize=8)
    bottom.grid(alpha=0.3)
    figure.suptitle(results["title"], fontsize=9)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, default=Path("models/default.onnx"))
    parser.add_argument("--url", help="stream to a running server instead of starting one")
    parser.add_argument("--pid", type=int, help="the running server's process id (with --url)")
    parser.add_argument("--streams", type=int, nargs="+", default=[1, 4, 8, 16])
    parser.add_argument("--rate", type=float, default=10.0, help="frames/s per stream")
    parser.add_argument("--seconds", type=float, default=20.0, help="sending time per case")
    parser.add_argument("--drop-policy", default="latest", choices=["latest", "none"])
    parser.add_argument("--quality", type=int, default=90, help="JPEG quality of the frames")
    parser.add_argument("--frames", type=int, default=50, help="distinct frames (cycled)")
    parser.add_argument("--threads", type=int, default=0, help="server onnxruntime threads")
    parser.add_argument(
        "--env", action="append", default=[], help="server setting KEY=VALUE (repeatable)"
    )
    parser.add_argument(
        "--variant",
        action="append",
        default=[],
        help="NAME:KEY=VALUE,KEY=VALUE: one more server with these settings on top of --env; "
        "the variants' servers run side by side and take turns at each stream count; the key "
        "CHECKOUT=DIR runs that variant's service from another checkout (a before/after run), "
        "MODEL=PATH serves another model file (e.g. the int8 copy)",
    )
    parser.add_argument("--no-engine", action="store_true", help="skip the engine timing")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--png", type=Path)
    parser.add_argument("--label", default="")
    args = parser.parse_args(argv)

    frames, source = load_frames(args.frames, args.quality)
    size = frame_size(frames[0])
    env = dict(item.split("=", 1) for item in args.env)
    results: dict[str, Any] = {
        "when": time.strftime("%Y-%m-%d %H:%M"),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs",
        "model": str(args.model),
        "frames": source,
        "server_env": env,
        "label": args.label,
        "cases": [],
    }
    engines: list[dict[str, Any]] = []
    if not args.no_engine:
        engines.append(engine_best(args.model, args.threads, frame=size))
    print(f"frames: {source}", flush=True)

    variants: dict[str, dict[str, str]] = {}
    for spec in args.variant or [":"]:
        name, _, pairs = spec.partition(":")
        variants[name] = {**env, **dict(p.split("=", 1) for p in pairs.split(",") if p)}
    results["variants"] = variants

    # The engine's own best, for each variant's model: onnxruntime with and without spinning (the
    # server runs without), so a case's "x engine beside" is against the model it served.
    def variant_model(settings: dict[str, str]) -> Path:
        return Path(settings.get("MODEL", args.model)).resolve()

    bench_engines: dict[Path, list[Engine]] = {}
    if not args.no_engine:
        for settings in variants.values():
            model = variant_model(settings)
            if model not in bench_engines:
                bench_engines[model] = [
                    Engine(model, intra_op_threads=args.threads, intra_op_spinning=spin)
                    for spin in (True, False)
                ]

    def engine_beside(model: Path) -> dict[str, Any] | None:
        if model not in bench_engines:
            return None
        runs = [
            engine_best(model, args.threads, (1, 8), 0.6, e, 8, frame=size)
            for e in bench_engines[model]
        ]
        best = max(runs, key=lambda r: r["best_fps"])
        return {
            **best,
            "model": str(model),
            "batch1_ms": min(r["batch1_ms"] for r in runs),
            "paced_batch1_ms_median": min(r["paced_batch1_ms_median"] for r in runs),
            "sustained_fps": max(r["sustained_fps"] for r in runs),
            "spinning": [r["best_fps"] for r in runs],
        }

    async def all_cases(servers: dict[str, tuple[str, int | None]]) -> None:
        for url, _ in servers.values():
            await run_case(url, frames, 1, args.rate, 2.0, args.drop_policy, None)  # warm up
        for streams in args.streams:
            for name, (url, pid) in servers.items():
                beside = engine_beside(variant_model(variants[name]))
                case = await run_case(
                    url, frames, streams, args.rate, args.seconds, args.drop_policy, pid
                )
                case["variant"] = name
                case["engine_beside"] = beside
                if beside:
                    case["x_engine_beside"] = case["answered_fps"] / beside["best_fps"]
                    case["x_engine_sustained"] = case["answered_fps"] / beside["sustained_fps"]
                results["cases"].append(case)
                lat = case["latency_ms"]
                print(
                    f"  {name:>10} {streams:>3} x {args.rate:g} Hz: "
                    f"{case['answered_fps']:.1f} answered/s, "
                    f"dropped {case['dropped']}/{case['sent']}, errors {case['errors']}, "
                    f"unanswered {case['unanswered']}, p50/p95/p99 "
                    f"{lat['p50'] or 0:.0f}/{lat['p95'] or 0:.0f}/{lat['p99'] or 0:.0f} ms, "
                    f"server CPU {1e3 * (case['server_cpu_s_per_answered'] or 0):.1f} ms/frame, "
                    "server parts (mean ms) "
                    + ", ".join(f"{k} {v:.1f}" for k, v in case["server_parts_mean_ms"].items())
                    + f" of mean latency {case['mean_latency_ms'] or 0:.1f}; "
                    f"load {case['load_average_before'][0]:.1f}, mean batch "
                    f"{case['mean_batch'] or 0:.2f}"
                    + (
                        f", engine beside {beside['best_fps']:.0f} frames/s best, "
                        f"{beside['sustained_fps']:.0f} sustained "
                        f"(b1 {beside['batch1_ms']:.1f} ms, paced at 10 Hz "
                        f"{beside['paced_batch1_ms_median']:.1f} ms median, "
                        f"{beside['cpu_ms_per_frame_best_batch']:.1f} CPU ms/frame)"
                        if beside
                        else ""
                    ),
                    flush=True,
                )

    if args.url:
        asyncio.run(all_cases({"": (args.url, args.pid)}))
    else:
        with contextlib.ExitStack() as stack:
            servers: dict[str, tuple[str, int | None]] = {}
            for name, settings in variants.items():
                log = REPO / "runs" / "load" / f"server-{os.getpid()}-{name or 'default'}.log"
                settings = dict(settings)
                checkout = settings.pop("CHECKOUT", None)
                model = variant_model(settings)
                settings.pop("MODEL", None)
                service = stack.enter_context(
                    ServiceProcess(
                        model,
                        settings,
                        log_path=log,
                        threads=args.threads,
                        cwd=checkout,
                    )
                )
                assert service.process is not None
                servers[name] = (service.ws_url, service.process.pid)
                results["model_info"] = {
                    k: v for k, v in service.model_info().items() if k != "metadata"
                }
            asyncio.run(all_cases(servers))
    if not args.no_engine:
        engines.append(engine_best(args.model, args.threads, frame=size))
        best = max(engines, key=lambda e: e["best_fps"])
        results["engine"] = {
            **best,
            "batch1_ms": min(e["batch1_ms"] for e in engines),
            "runs": engines,
        }
    else:
        results["engine"] = {"best_fps": float("nan"), "batch1_ms": float("nan")}
    results["title"] = (
        f"{args.model.name}, {args.rate:g} Hz per stream, {args.drop_policy}; engine best "
        f"{results['engine']['best_fps']:.0f} frames/s (batch {results['engine'].get('best_batch')}"
        f" at {'x'.join(str(v) for v in results['engine'].get('served_shape', []))})"
        f", batch-1 {results['engine']['batch1_ms']:.1f} ms; {results['when']}"
    )
    print(results["title"])
    print(table(results))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1) + "\n")
    if args.png:
        plot(results, args.png)
    return results


if __name__ == "__main__":
    main()
