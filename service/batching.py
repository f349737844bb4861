"""Where model steps run: worker threads, optionally batching several streams' frames per call.

Every stream's next frame depends on its previous state, so a stream has at most one step queued
here at a time; micro-batching therefore gathers *different* streams' frames (their states stacked
and scattered back by :meth:`service.engine.Engine.run`), like Triton's sequence batcher. With
micro-batching off each call carries one frame. ``bench/service.py`` measures both and decides the
default (:attr:`service.settings.Settings.micro_batching`).

With ``workers > 1`` several threads take requests from one queue and call the (thread-safe)
onnxruntime sessions at once: different streams' frames run side by side
(:attr:`service.settings.Settings.inference_workers`). Given a ``parallel_engine`` (the same model
on fewer intra-op threads), a call that finds no other call running and nothing queued runs on
``engine`` (all cores: the lowest latency for one stream); the others run on ``parallel_engine``,
so under load each core runs its own frame instead of sharing every frame's convolutions. A
stream's own steps stay in order because it waits for one step's answer before it queues the next.

A micro-batch holds frames of one input shape only (a content-shaped model's streams run at their
own shapes): a call gathers the oldest queued frame and then only queued frames of its shape; the
others wait, in order, for a later call (:class:`ShapeQueue`).
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from service.engine import Engine, RecurrentState, StepResult, UInt8Image

BatchObserver = Callable[[int, float], None]


@dataclass
class _Request:
    image: UInt8Image
    state: RecurrentState
    future: asyncio.Future[StepResult]
    loop: asyncio.AbstractEventLoop


class ShapeQueue:
    """A thread-safe FIFO of step requests that hands out the oldest one, or the oldest one of a
    given image shape (``None`` items are the workers' stop sentinels)."""

    def __init__(self) -> None:
        self._items: deque[_Request | None] = deque()
        self._ready = threading.Condition()

    def put(self, item: _Request | None) -> None:
        with self._ready:
            self._items.append(item)
            self._ready.notify_all()

    def get(self) -> _Request | None:
        """The oldest item (waits for one)."""
        with self._ready:
            while not self._items:
                self._ready.wait()
            return self._items.popleft()

    def get_matching(self, shape: tuple[int, ...], deadline: float) -> _Request | None:
        """The oldest request whose image has ``shape``, waiting until ``deadline``
        (``time.perf_counter()``) for one; None when none comes in time. A stop sentinel ends the
        search: nothing behind it is taken, and it stays queued."""
        with self._ready:
            while True:
                for index, item in enumerate(self._items):
                    if item is None:
                        return None
                    if item.image.shape == shape:
                        del self._items[index]
                        return item
                remaining = deadline - time.perf_counter()
                if remaining <= 0:
                    return None
                self._ready.wait(remaining)

    def qsize(self) -> int:
        with self._ready:
            return len(self._items)

    def empty(self) -> bool:
        return self.qsize() == 0


def _resolve(future: asyncio.Future[StepResult], result: StepResult | BaseException) -> None:
    if future.done():  # the waiting stream went away
        return
    if isinstance(result, BaseException):
        future.set_exception(result)
    else:
        future.set_result(result)


class InferenceScheduler:
    """Runs :meth:`Engine.run` on a worker thread and hands results back to the event loop.

    Args:
        engine: the model.
        micro_batching: gather queued frames of several streams into one call.
        max_batch_size: the largest such call (capped by a model with a fixed batch size).
        batch_wait_ms: after the first frame, wait this long for more (0: take only what is queued).
        observer: called with ``(batch_size, seconds)`` after each call (metrics); from any
            worker thread.
        workers: threads calling the engine at once.
        parallel_engine: the same model for calls made while another is running (see above);
            ``None``: every call uses ``engine``.
    """

    def __init__(
        self,
        engine: Engine,
        micro_batching: bool = False,
        max_batch_size: int = 8,
        batch_wait_ms: float = 0.0,
        observer: BatchObserver | None = None,
        workers: int = 1,
        parallel_engine: Engine | None = None,
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.engine = engine
        self.workers = workers
        self.parallel_engine = parallel_engine if workers > 1 else None
        self._running = 0  # calls in progress (guarded by _lock)
        limit = max_batch_size if micro_batching else 1
        if engine.max_batch_size is not None:
            limit = min(limit, engine.max_batch_size)
        self.max_batch_size = max(1, limit)
        self.micro_batching = self.max_batch_size > 1
        self.batch_wait_s = batch_wait_ms / 1000.0
        self.observer = observer
        self._queue = ShapeQueue()
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self) -> None:
        """Start the workers unless they run (every step calls this; :meth:`stop` ends them)."""
        if self._threads:
            return
        with self._lock:
            while len(self._threads) < self.workers:
                thread = threading.Thread(
                    target=self._work, name=f"horizon-inference-{len(self._threads)}", daemon=True
                )
                thread.start()
                self._threads.append(thread)

    def stop(self, timeout_s: float = 5.0) -> None:
        """Finish queued steps, then end the worker threads."""
        with self._lock:
            threads, self._threads = self._threads, []
        for _ in threads:
            self._queue.put(None)
        deadline = time.monotonic() + timeout_s
        for thread in threads:
            thread.join(max(0.0, deadline - time.monotonic()))

    @property
    def queued(self) -> int:
        return self._queue.qsize()

    # -- use --------------------------------------------------------------------------------------
    async def step(self, image: UInt8Image, state: RecurrentState) -> StepResult:
        """Run one frame with its stream's state; returns the output and the next state."""
        self.start()
        loop = asyncio.get_running_loop()
        future: asyncio.Future[StepResult] = loop.create_future()
        self._queue.put(_Request(image, state, future, loop))
        return await future

    # -- worker -----------------------------------------------------------------------------------
    def _collect(self, first: _Request) -> list[_Request]:
        """``first`` and up to ``max_batch_size - 1`` queued requests of its image shape."""
        batch = [first]
        deadline = time.perf_counter() + self.batch_wait_s
        while len(batch) < self.max_batch_size:
            item = self._queue.get_matching(first.image.shape, deadline)
            if item is None:
                break
            batch.append(item)
        return batch

    def _claim(self) -> Engine:
        """The engine for the call about to start: ``engine`` when it is the only one."""
        with self._lock:
            alone = self._running == 0 and self._queue.empty()
            self._running += 1
        if alone or self.parallel_engine is None:
            return self.engine
        return self.parallel_engine

    def _work(self) -> None:
        while True:
            first = self._queue.get()
            if first is None:
                return
            batch = self._collect(first) if self.max_batch_size > 1 else [first]
            engine = self._claim()
            started = time.perf_counter()
            results: list[StepResult] | BaseException
            try:
                results = engine.run([r.image for r in batch], [r.state for r in batch])
            except Exception as exc:  # delivered to every waiting stream
                results = exc
            finally:
                with self._lock:
                    self._running -= 1
            elapsed = time.perf_counter() - started
            if self.observer is not None:
                self.observer(len(batch), elapsed)
            for index, request in enumerate(batch):
                outcome = results if isinstance(results, BaseException) else results[index]
                with contextlib.suppress(RuntimeError):  # the event loop is closed
                    request.loop.call_soon_threadsafe(_resolve, request.future, outcome)
