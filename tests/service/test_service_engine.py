"""The engine and the scheduler: contract checks, batched steps equal single steps, micro-batching."""

from __future__ import annotations

import asyncio
import json
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import pytest
from fastapi.testclient import TestClient
from service_harness import Reference, assert_line, batch_tolerance_px, make_settings, png_frames

from horizon.model_metadata import METADATA_KEY
from service.batching import InferenceScheduler
from service.context import ServiceContext, parallel_threads
from service.engine import Engine, ModelError, StepResult

ClientFactory = Callable[..., TestClient]


def test_batched_run_equals_single_runs(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal"])
    assert engine.max_batch_size is None  # dynamic batch
    frames = [engine.prepare(f).image for f in png_frames(3, 320, 240, seed=40)[0]]
    rng = np.random.default_rng(0)
    states = [
        tuple(rng.normal(size=a.shape).astype(np.float32) for a in engine.zero_state())
        for _ in frames
    ]
    batched = engine.run(frames, states)
    for image, state, together in zip(frames, states, batched, strict=True):
        (alone,) = engine.run([image], [state])
        assert together.offset == pytest.approx(alone.offset, abs=1e-6)
        assert together.slope == pytest.approx(alone.slope, abs=1e-6)
        for a, b in zip(together.state, alone.state, strict=True):
            assert a.shape == (1, 4, 2, 3)
            np.testing.assert_allclose(a, b, atol=1e-6)


def test_fixed_batch_model_is_split_and_never_micro_batched(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal_batch1"])
    assert engine.max_batch_size == 1
    frames = [engine.prepare(f).image for f in png_frames(3, 100, 80, seed=41)[0]]
    results = engine.run(frames, [engine.zero_state()] * 3)
    assert len(results) == 3
    assert InferenceScheduler(engine, micro_batching=True).max_batch_size == 1


def test_fixed_batch_above_one_is_filled(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal_batch3"])
    reference = Engine(toy_models["temporal"])
    frames = [engine.prepare(f).image for f in png_frames(5, 100, 80, seed=43)[0]]
    for count in (1, 2, 5):
        got = engine.run(frames[:count], [engine.zero_state()] * count)
        want = reference.run(frames[:count], [reference.zero_state()] * count)
        assert [r.offset for r in got] == pytest.approx([r.offset for r in want], abs=1e-6)
    assert InferenceScheduler(engine, micro_batching=True, max_batch_size=8).max_batch_size == 3


def test_contract_violations_are_reported(toy_models: dict[str, Path], tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="does not exist"):
        Engine(tmp_path / "missing.onnx")
    model = onnx.load(str(toy_models["temporal"]))
    del model.metadata_props[:]
    bare = tmp_path / "bare.onnx"
    onnx.save(model, str(bare))
    with pytest.raises(ModelError, match="no 'horizon' metadata"):
        Engine(bare)
    model = onnx.load(str(toy_models["temporal"]))
    meta = json.loads(model.metadata_props[0].value)
    meta["input_width"] = 97
    onnx.helper.set_model_props(model, {METADATA_KEY: json.dumps(meta)})
    wrong = tmp_path / "wrong.onnx"
    onnx.save(model, str(wrong))
    with pytest.raises(ModelError, match="W=96 but the metadata says 97"):
        Engine(wrong)
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ModelError, match="cannot load"):
        Engine(tmp_path / "junk.onnx")


def test_scheduler_batches_concurrent_streams(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal"])
    sizes: list[int] = []
    scheduler = InferenceScheduler(
        engine,
        micro_batching=True,
        max_batch_size=4,
        batch_wait_ms=50.0,
        observer=lambda size, _: sizes.append(size),
    )
    frames = [engine.prepare(f).image for f in png_frames(4, 200, 100, seed=42)[0]]

    async def run_all() -> list[float]:
        results = await asyncio.gather(
            *(scheduler.step(image, engine.zero_state()) for image in frames)
        )
        return [r.offset for r in results]

    try:
        offsets = asyncio.run(run_all())
    finally:
        scheduler.stop()
    assert max(sizes) > 1 and sum(sizes) == 4
    for image, offset in zip(frames, offsets, strict=True):
        assert offset == pytest.approx(
            engine.run([image], [engine.zero_state()])[0].offset, abs=1e-6
        )


def _streams_match_references(
    client: TestClient, model: Path, sizes: list[int], steps: int, batched: bool
) -> None:
    """Several websocket streams, one frame each per round: every answer is that stream's own line."""
    data = [png_frames(steps, width, 240, seed=50 + s) for s, width in enumerate(sizes)]
    references = [Reference(model) for _ in sizes]
    sockets = [client.websocket_connect("/v1/stream") for _ in sizes]
    streams = [s.__enter__() for s in sockets]
    try:
        for ws in streams:
            ws.send_text(json.dumps({"type": "start"}))
            assert ws.receive_json()["type"] == "started"
        for i in range(steps):
            for s, ws in enumerate(streams):
                ws.send_bytes(data[s][1][i])
            for s, ws in enumerate(streams):
                message = ws.receive_json()
                assert message["frame"] == i
                width, height = message["image_size"]
                tol = batch_tolerance_px(width, height) if batched else 1e-6
                assert_line(message["horizon"], references[s].step(data[s][0][i]), tol=tol)
    finally:
        for s in reversed(sockets):
            s.__exit__(None, None, None)


def test_micro_batched_streams_match_their_references(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    client = client_factory(micro_batching=True, max_batch_size=4, batch_wait_ms=5.0)
    _streams_match_references(client, toy_models["temporal"], [320, 360, 400], 4, batched=True)


def test_streams_over_several_workers_match_their_references(
    client_factory: ClientFactory, toy_models: dict[str, Path]
) -> None:
    client = client_factory(inference_workers=2)
    _streams_match_references(client, toy_models["temporal"], [320, 320, 320], 3, batched=False)


class _FakeEngine:
    """Stands in for an Engine: records each call under its name; with a barrier, every call
    waits until the barrier's parties are inside at once (BrokenBarrierError when they are not)."""

    max_batch_size = None

    def __init__(self, name: str = "solo", used: list[str] | None = None, parties: int = 0) -> None:
        self.name = name
        self.used = used if used is not None else []
        self.barrier = threading.Barrier(parties, timeout=2.0) if parties else None

    def run(self, images: list[Any], states: list[Any]) -> list[StepResult]:
        self.used.append(self.name)
        if self.barrier is not None:
            self.barrier.wait()
        return [StepResult(0.0, 0.0, ()) for _ in images]


def _step_all(scheduler: InferenceScheduler, count: int) -> list[StepResult | BaseException]:
    async def go() -> list[StepResult | BaseException]:
        image = np.zeros((2, 2, 3), np.uint8)
        return await asyncio.gather(
            *(scheduler.step(image, ()) for _ in range(count)), return_exceptions=True
        )

    try:
        return asyncio.run(go())
    finally:
        scheduler.stop()


def test_two_workers_run_two_streams_at_once() -> None:
    engine = _FakeEngine(parties=2)
    results = _step_all(InferenceScheduler(engine, workers=2), 2)  # type: ignore[arg-type]
    assert all(isinstance(r, StepResult) for r in results)
    assert engine.used == ["solo", "solo"]


def test_one_worker_runs_one_call_at_a_time() -> None:
    engine = _FakeEngine(parties=2)
    results = _step_all(InferenceScheduler(engine, workers=1), 2)  # type: ignore[arg-type]
    assert all(isinstance(r, threading.BrokenBarrierError) for r in results)


def test_workers_keep_each_streams_state_in_order(toy_models: dict[str, Path]) -> None:
    engine = Engine(toy_models["temporal"], intra_op_threads=1)
    scheduler = InferenceScheduler(engine, workers=3)
    clips = [
        [engine.prepare(f).image for f in png_frames(5, 200, 100, seed=60 + s)[0]] for s in range(4)
    ]

    async def stream(frames: list[Any]) -> list[float]:
        state, offsets = engine.zero_state(), []
        for image in frames:
            result = await scheduler.step(image, state)
            state = result.state
            offsets.append(result.offset)
        return offsets

    async def all_streams() -> list[list[float]]:
        return await asyncio.gather(*(stream(frames) for frames in clips))

    try:
        got = asyncio.run(all_streams())
    finally:
        scheduler.stop()
    for frames, offsets in zip(clips, got, strict=True):
        state, expected = engine.zero_state(), []
        for image in frames:
            (result,) = engine.run([image], [state])
            state = result.state
            expected.append(result.offset)
        assert offsets == pytest.approx(expected, abs=1e-6)


def test_stop_ends_every_worker_and_start_brings_them_back() -> None:
    engine = _FakeEngine()
    scheduler = InferenceScheduler(engine, workers=3)  # type: ignore[arg-type]
    scheduler.start()
    threads = list(scheduler._threads)
    assert len(threads) == 3 and all(t.is_alive() for t in threads)
    scheduler.stop()
    assert not any(t.is_alive() for t in threads)
    results = _step_all(scheduler, 4)  # steps after a stop start the workers again
    assert all(isinstance(r, StepResult) for r in results) and len(engine.used) == 4
    with pytest.raises(ValueError, match="at least 1"):
        InferenceScheduler(engine, workers=0)  # type: ignore[arg-type]


def test_workers_share_the_cores_unless_threads_are_set(toy_models: dict[str, Path]) -> None:
    cores = len(os.sched_getaffinity(0))
    model = toy_models["temporal"]
    assert parallel_threads(make_settings(model, inference_workers=1)) is None
    assert parallel_threads(make_settings(model)) == max(1, cores // 2)  # the default: 2 workers
    assert parallel_threads(make_settings(model, inference_workers=64)) == 1
    assert parallel_threads(make_settings(model, inference_workers=2, intra_op_threads=3)) is None
    context = ServiceContext.create(make_settings(model, inference_workers=2))
    try:
        assert context.scheduler.parallel_engine is not None
        assert context.scheduler.parallel_engine is not context.engine
    finally:
        context.close()
    context = ServiceContext.create(make_settings(model, inference_workers=1))
    try:
        assert context.scheduler.parallel_engine is None
    finally:
        context.close()


def test_a_call_alone_runs_on_all_cores_and_concurrent_ones_on_the_parallel_session() -> None:
    used: list[str] = []
    solo, parallel = _FakeEngine("solo", used), _FakeEngine("parallel", used)
    scheduler = InferenceScheduler(solo, workers=2, parallel_engine=parallel)  # type: ignore[arg-type]

    async def one_at_a_time() -> None:
        for _ in range(5):
            await scheduler.step(np.zeros((2, 2, 3), np.uint8), ())

    try:
        asyncio.run(one_at_a_time())
    finally:
        scheduler.stop()
    assert used == ["solo"] * 5
    used.clear()
    solo.barrier = parallel.barrier = threading.Barrier(2, timeout=2.0)
    results = _step_all(InferenceScheduler(solo, workers=2, parallel_engine=parallel), 2)  # type: ignore[arg-type]
    assert all(isinstance(r, StepResult) for r in results)  # the two calls overlapped
    assert "parallel" in used and len(used) == 2  # the second call never runs on "solo"
    assert InferenceScheduler(solo, workers=1, parallel_engine=parallel).parallel_engine is None  # type: ignore[arg-type]
