"""Everything one app shares between requests: settings, model, scheduler, streams, metrics."""

from __future__ import annotations

import asyncio
import logging
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Protocol

from service.batching import InferenceScheduler
from service.engine import Engine
from service.metrics import ServiceMetrics
from service.registry import StreamRegistry
from service.settings import Settings

logger = logging.getLogger("service")


def parallel_threads(settings: Settings) -> int | None:
    """Intra-op threads of the second session that several inference workers use while another
    call runs: the cores shared among the workers. ``None`` (no second session) with one worker,
    or when ``intra_op_threads`` is set (every call then uses those)."""
    if settings.intra_op_threads or settings.inference_workers == 1:
        return None
    return max(1, len(os.sched_getaffinity(0)) // settings.inference_workers)


class Drainable(Protocol):
    def begin_drain(self) -> None: ...


@dataclass
class ServiceContext:
    """The app's shared state (``app.state.context``)."""

    settings: Settings
    engine: Engine
    scheduler: InferenceScheduler
    registry: StreamRegistry
    metrics: ServiceMetrics
    decode_pool: ThreadPoolExecutor
    draining: bool = False
    sessions: set[Drainable] = field(default_factory=set)
    rest_in_flight: int = 0  # REST images being read, decoded or run (the event loop's own count)

    @classmethod
    def create(cls, settings: Settings, engine: Engine | None = None) -> ServiceContext:
        threads = parallel_threads(settings)
        parallel = None
        if engine is None and threads is not None:
            parallel = Engine(
                settings.model, threads, settings.inter_op_threads, settings.intra_op_spinning
            )
        engine = engine or Engine(
            settings.model,
            settings.intra_op_threads,
            settings.inter_op_threads,
            settings.intra_op_spinning,
        )
        metrics = ServiceMetrics()
        scheduler = InferenceScheduler(
            engine,
            micro_batching=settings.micro_batching,
            max_batch_size=settings.max_batch_size,
            batch_wait_ms=settings.batch_wait_ms,
            observer=metrics.observe_batch,
            workers=settings.inference_workers,
            parallel_engine=parallel,
        )
        registry = StreamRegistry(settings.max_streams, settings.resume_ttl_s)
        pool = ThreadPoolExecutor(settings.decode_threads, thread_name_prefix="horizon-decode")
        return cls(settings, engine, scheduler, registry, metrics, pool)

    async def drain(self, timeout_s: float) -> None:
        """Stop taking frames, answer those received, close every stream with 1001."""
        self.draining = True
        for session in list(self.sessions):
            session.begin_drain()
        deadline = time.monotonic() + timeout_s
        while self.sessions and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        if self.sessions:
            logger.warning("drain timed out with %d streams open", len(self.sessions))

    def close(self) -> None:
        self.scheduler.stop()
        self.decode_pool.shutdown(wait=False, cancel_futures=True)
