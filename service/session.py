"""One websocket connection of ``/v1/stream``: moves bytes between the socket and a StreamState.

Two tasks per connection. The *receiver* (:mod:`service.receiver`) reads messages, numbers frames,
checks their headers, applies backpressure and puts frames and control messages (``reset``,
``config``, ``stop``) into one ordered queue. The *processor* (here) takes them in order: decodes and
fits a frame on the decode pool (under drop policy ``none`` the next waiting frame is decoded
meanwhile), runs the model step through the scheduler with the stream's state, folds the output into
the :class:`~service.stream.StreamState` and answers; control messages are applied in their place
(:mod:`service.controls`). This module holds the connection's life: accept, authenticate, open or
resume the stream, send, close.

Backpressure and ordering live in :class:`service.pipeline.FramePipeline` (see there): at most
``max_in_flight`` frames received and unanswered; ``latest`` drops the oldest waiting frame and
answers ``{"type": "dropped", "frame": i}`` at once, ``none`` stops reading the socket so its flow
control slows the client. Every frame gets exactly one ``horizon``, ``dropped`` or ``error``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Awaitable, Mapping
from typing import Any

from pydantic import BaseModel, ValidationError
from starlette.websockets import WebSocket, WebSocketState

from horizon.edges import Segments
from horizon.geometry import GeometryError
from horizon.motion import Epipole
from service.auth import key_is_valid, request_key
from service.connection import Disconnected
from service.context import ServiceContext
from service.controls import apply_calibration_option, apply_control
from service.engine import PreparedFrame, Shape
from service.images import ImageError, ImageTooLarge
from service.logs import log_event
from service.pipeline import Control, FramePipeline, Outcome, QueuedFrame
from service.protocol import (
    CLIENT_MESSAGE,
    ErrorMessage,
    ModelInfo,
    StartedMessage,
    StartMessage,
    TimingsModel,
    horizon_message,
    to_text,
)
from service.receiver import Receiver, validation_text
from service.registry import (
    CLOSE_GOING_AWAY,
    CLOSE_INTERNAL,
    CLOSE_NORMAL,
    CLOSE_POLICY,
    CLOSE_TRY_AGAIN,
    StreamRefused,
)
from service.stream import UNSET, StreamState

logger = logging.getLogger("service.stream")


async def _none() -> None:
    """Nothing, awaited beside the model step when a frame has no segments or epipole to find."""


class StreamSession:
    """Serves one websocket connection; see the module docstring."""

    def __init__(self, context: ServiceContext, websocket: WebSocket) -> None:
        self.context = context
        self.settings = context.settings
        self.metrics = context.metrics
        self.websocket = websocket
        self.stream: StreamState | None = None
        self.pipeline = FramePipeline(context.settings.max_in_flight)
        self.receiver = Receiver(self)
        self.drain_event = asyncio.Event()
        self.consecutive_errors = 0
        self._send_lock = asyncio.Lock()
        self.closed = False

    # -- entry ------------------------------------------------------------------------------------
    async def run(self) -> None:
        self.context.sessions.add(self)
        try:
            await self._run()
        finally:
            self.context.sessions.discard(self)

    def begin_drain(self) -> None:
        """Server shutdown: stop reading, answer what was received, close with 1001."""
        self.drain_event.set()

    async def _run(self) -> None:
        ws = self.websocket
        key = request_key(ws.headers, ws.query_params, allow_query=True)
        await ws.accept()
        if not key_is_valid(key, self.settings.api_keys):
            await self._refuse("unauthorized", "missing or wrong API key", CLOSE_POLICY)
            return
        if self.context.draining:
            await self._refuse("overloaded", "the server is shutting down", CLOSE_TRY_AGAIN)
            return
        first = await self.receiver.next_message()
        if first == "idle":
            await self._refuse(
                "idle_timeout", f"no message for {self.settings.idle_timeout_s:g} s", CLOSE_NORMAL
            )
            return
        if first == "drain":
            await self.close(CLOSE_GOING_AWAY, "server shutting down")
            return
        if not isinstance(first, Mapping):
            return
        start: StartMessage | None = None
        backlog: Mapping[str, Any] | None = first
        start_error: str | None = None
        if first.get("text") is not None:
            try:
                parsed = CLIENT_MESSAGE.validate_json(first["text"])
            except ValidationError as exc:
                start_error = validation_text(exc)
                backlog = None
            else:
                if isinstance(parsed, StartMessage):
                    start, backlog = parsed, None
        try:
            stream, resumed = self._open(start)
        except StreamRefused as refused:
            await self._refuse(refused.code, refused.message, refused.close_code)
            return
        self.stream = stream
        self.metrics.active_streams.inc()
        log_event(logger, "stream_open", stream_id=stream.stream_id, resumed=resumed)
        outcome: Outcome = "disconnect"
        processor = asyncio.create_task(self._process())
        try:
            await self.send(
                StartedMessage(
                    stream_id=stream.stream_id,
                    resume_token=stream.resume_token,
                    resumed=resumed,
                    next_frame=stream.frames_received,
                    model=ModelInfo(**self.context.engine.info()),
                )
            )
            if start_error is not None:
                await self.error("bad_message", start_error)
            first_outcome = await self.receiver.handle(backlog) if backlog is not None else None
            outcome = first_outcome if first_outcome is not None else await self.receiver.loop()
            if outcome in ("stop", "drain", "idle"):
                await processor
        except Disconnected:
            outcome = "disconnect"
        finally:
            if not processor.done():
                processor.cancel()
                with contextlib.suppress(BaseException):
                    await processor
            self.metrics.active_streams.dec()
            registry = self.context.registry
            if outcome in ("disconnect", "idle"):
                registry.detach(stream)
            else:
                registry.close(stream)
            self.metrics.resumable_streams.set(len(registry.detached))
            log_event(
                logger,
                "stream_closed",
                stream_id=stream.stream_id,
                outcome=outcome,
                frames=stream.frames_received,
                processed=stream.frames_processed,
                dropped=stream.dropped,
                errors=stream.errors,
            )

    def _open(self, start: StartMessage | None) -> tuple[StreamState, bool]:
        settings = self.settings
        engine = self.context.engine

        def factory(stream_id: str, token: str) -> StreamState:
            return StreamState.for_engine(
                engine,
                stream_id,
                token,
                smoothing=settings.smoothing,
                drop_policy=settings.drop_policy,
                calibration=settings.calibration_params() if settings.calibration else None,
                calibration_defaults=settings.calibration_params(),
                edges=settings.calibration_edges,
                motion=settings.calibration_motion,
            )

        stream_id = start.stream_id if start else None
        token = start.resume_token if start else None
        stream, resumed = self.context.registry.open(stream_id, token, factory)
        if start is not None:
            stream.configure(
                smoothing=UNSET if start.smoothing is None else start.smoothing,
                intrinsics=UNSET if start.intrinsics is None else start.intrinsics.to_intrinsics(),
                drop_policy=UNSET if start.drop_policy is None else start.drop_policy,
            )
            if start.calibration is not None:
                apply_calibration_option(stream, start.calibration)
        return stream, resumed

    # -- sending ----------------------------------------------------------------------------------
    async def send(self, message: BaseModel) -> None:
        if self.closed:
            raise Disconnected
        try:
            async with self._send_lock:
                await self.websocket.send_text(to_text(message))
        except Exception as exc:  # starlette/uvicorn raise several types once the peer is gone
            self.closed = True
            raise Disconnected from exc

    async def error(self, code: str, message: str, frame: int | None = None) -> None:
        self.metrics.errors.labels(code=code).inc()
        if self.stream is not None and frame is not None:
            self.stream.record_error()
        log_event(
            logger,
            "error",
            logging.INFO,
            stream_id=self.stream.stream_id if self.stream else None,
            code=code,
            frame=frame,
            detail=message,
        )
        await self.send(ErrorMessage(code=code, message=message, frame=frame))

    async def close(self, code: int, reason: str = "") -> None:
        if self.closed:
            return
        self.closed = True
        with contextlib.suppress(Exception):
            if self.websocket.application_state != WebSocketState.DISCONNECTED:
                await self.websocket.close(code, reason)

    async def _refuse(self, code: str, message: str, close_code: int) -> None:
        with contextlib.suppress(Disconnected):
            await self.error(code, message)
        await self.close(close_code, code)

    def require_stream(self) -> StreamState:
        if self.stream is None:
            raise RuntimeError("no stream is open")
        return self.stream

    # -- processing -------------------------------------------------------------------------------
    def _start_decode(self, item: QueuedFrame) -> None:
        if item.decoded is None and item.error is None and item.header is not None:
            item.decoded = self._decode(item, self.require_stream().input_shape)

    def _decode(self, item: QueuedFrame, shape: Shape | None) -> asyncio.Future[PreparedFrame]:
        """Decode and fit ``item`` on the decode pool into ``shape`` (see :meth:`Engine.fit_for`)."""
        loop = asyncio.get_running_loop()
        engine, header, data = self.context.engine, item.header, item.data
        if header is None:
            raise RuntimeError(f"frame {item.frame} has no header to decode")
        stream = self.require_stream()
        reduce, edges, motion = self.settings.decode_reduced, stream.uses_edges, stream.uses_motion
        return asyncio.ensure_future(
            loop.run_in_executor(
                self.context.decode_pool,
                # the segments are found later, while the model steps (see _process_frame)
                lambda: engine.prepare_encoded(data, header, reduce, shape, edges, motion),
            )
        )

    async def _process(self) -> None:
        try:
            while True:
                item = await self.pipeline.take()
                if isinstance(item, Control):
                    if await apply_control(self, item):
                        return
                    continue
                try:
                    await self._process_frame(item)
                finally:
                    if item is self.pipeline.processing:
                        self.pipeline.finish()
        except Disconnected:
            return
        except asyncio.CancelledError:
            raise
        except Exception:
            logger.exception("stream processor failed")
            with contextlib.suppress(Disconnected):
                await self.error("internal", "internal error; the stream is closed")
            await self.close(CLOSE_INTERNAL, "internal error")

    async def _process_frame(self, item: QueuedFrame) -> None:
        taken_at = time.perf_counter()
        stream = self.require_stream()
        if item.error is not None:
            self.consecutive_errors += 1
            await self.error(item.error.code, str(item.error), item.frame)
            return
        self._start_decode(item)
        # Decode the next frame meanwhile only when it cannot be dropped: under ``latest`` a
        # waiting frame is the one a newer frame replaces, and its decoding would be wasted.
        nxt = self.pipeline.next_waiting_frame()
        if nxt is not None and stream.drop_policy == "none":
            self._start_decode(nxt)
        if item.decoded is None:
            raise RuntimeError(f"frame {item.frame} has no decode task")
        try:
            prepared = await item.decoded
            # A content-shaped stream's frame decoded ahead before the stream's shape was
            # committed (or before a reset) is fitted again into the shape it runs at now.
            # So is one decoded ahead without its segments (grey frame) before its stream turned
            # edges (motion) on.
            shape = stream.input_shape
            fit = self.context.engine.fit_for(prepared.width, prepared.height, shape)
            if (
                prepared.fit != fit
                or (stream.uses_edges and prepared.edge_grey is None)
                or (stream.uses_motion and prepared.motion is None)
            ):
                prepared = await self._decode(item, shape)
        except ImageError as exc:
            self.consecutive_errors += 1
            code = "too_large" if isinstance(exc, ImageTooLarge) else "bad_image"
            await self.error(code, str(exc), item.frame)
            return
        decoded_at = time.perf_counter()
        step = self.context.scheduler.step(prepared.image, stream.state_for(prepared.input_size))
        loop = asyncio.get_running_loop()
        # The segments and the epipole on the decode pool while the model steps (they read,
        # never change, the stream; nothing else of this stream runs until this frame is
        # answered).
        lines: Awaitable[Segments | None]
        travel: Awaitable[Epipole | None]
        if stream.uses_edges and prepared.edge_grey is not None:
            lines = loop.run_in_executor(self.context.decode_pool, prepared.find_segments)
        else:
            lines = _none()
        if stream.uses_motion and prepared.motion is not None:
            grey = prepared.motion
            travel = loop.run_in_executor(
                self.context.decode_pool, lambda: stream.epipole_for(grey)
            )
        else:
            travel = _none()
        result, segments, point = await asyncio.gather(step, lines, travel)
        stepped_at = time.perf_counter()
        try:
            estimate = stream.observe(
                item.frame, prepared.fit, result, segments, prepared.motion, point
            )
        except GeometryError as exc:
            self.consecutive_errors += 1
            await self.error("model_error", f"the model's output is unusable: {exc}", item.frame)
            return
        self.consecutive_errors = 0
        answered_at = time.perf_counter()
        latency_s = answered_at - item.received_at
        self.metrics.frames.labels(transport="websocket").inc()
        self.metrics.latency.labels(transport="websocket").observe(latency_s)
        # Consecutive intervals of one clock, so the parts add up to latency_ms exactly.
        timings = TimingsModel(
            queued=(taken_at - item.received_at) * 1e3,
            decode=(decoded_at - taken_at) * 1e3,
            model=(stepped_at - decoded_at) * 1e3,
            answer=(answered_at - stepped_at) * 1e3,
        )
        await self.send(
            horizon_message(
                estimate,
                latency_ms=latency_s * 1000.0,
                dropped=stream.dropped,
                seq=item.seq,
                timestamp=item.timestamp,
                timings_ms=timings,
            )
        )
