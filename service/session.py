"""One websocket connection of ``/v1/stream``: moves bytes between the socket and a StreamState.

Two tasks per connection. The *receiver* reads messages, numbers frames, checks their headers,
applies backpressure and puts frames and control messages (``reset``, ``config``, ``stop``) into one
ordered queue. The *processor* takes them in order: decodes and fits a frame on the decode pool
(the next waiting frame is decoded meanwhile), runs the model step through the scheduler with the
stream's state, folds the output into the :class:`~service.stream.StreamState` and answers.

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
from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel, ValidationError
from starlette.websockets import WebSocket, WebSocketState

from horizon.geometry import GeometryError
from service.auth import key_is_valid, request_key
from service.context import ServiceContext
from service.images import ImageError, ImageTooLarge, check_limits
from service.logs import log_event
from service.pipeline import Control, FramePipeline, Outcome, QueuedFrame, QueueFull
from service.protocol import (
    CLIENT_MESSAGE,
    ConfigMessage,
    ConfiguredMessage,
    DroppedMessage,
    ErrorMessage,
    IntrinsicsModel,
    MetaMessage,
    ModelInfo,
    ResetMessage,
    StartedMessage,
    StartMessage,
    StopMessage,
    StoppedMessage,
    horizon_message,
    to_text,
)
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

MAX_TEXT_BYTES = 64 * 1024


class _Disconnected(Exception):
    """The client is gone."""


class _Abuse(Exception):
    """The client breaks the protocol badly enough to be closed with 1008."""


class StreamSession:
    """Serves one websocket connection; see the module docstring."""

    def __init__(self, context: ServiceContext, websocket: WebSocket) -> None:
        self.context = context
        self.settings = context.settings
        self.metrics = context.metrics
        self.websocket = websocket
        self.stream: StreamState | None = None
        self.pipeline = FramePipeline(context.settings.max_in_flight)
        self._drain = asyncio.Event()
        self._pending_meta: MetaMessage | None = None
        self._consecutive_errors = 0
        self._send_lock = asyncio.Lock()
        self._closed = False

    # -- entry ------------------------------------------------------------------------------------
    async def run(self) -> None:
        self.context.sessions.add(self)
        try:
            await self._run()
        finally:
            self.context.sessions.discard(self)

    def begin_drain(self) -> None:
        """Server shutdown: stop reading, answer what was received, close with 1001."""
        self._drain.set()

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
        first = await self._next_message()
        if first == "idle":
            await self._refuse(
                "idle_timeout", f"no message for {self.settings.idle_timeout_s:g} s", CLOSE_NORMAL
            )
            return
        if first == "drain":
            await self._close(CLOSE_GOING_AWAY, "server shutting down")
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
                start_error = _validation_text(exc)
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
            await self._send(
                StartedMessage(
                    stream_id=stream.stream_id,
                    resume_token=stream.resume_token,
                    resumed=resumed,
                    next_frame=stream.frames_received,
                    model=ModelInfo(**self.context.engine.info()),
                )
            )
            if start_error is not None:
                await self._error("bad_message", start_error)
            first_outcome = await self._handle(backlog) if backlog is not None else None
            outcome = first_outcome if first_outcome is not None else await self._receive_loop()
            if outcome in ("stop", "drain", "idle"):
                await processor
        except _Disconnected:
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
            return StreamState(
                stream_id,
                token,
                engine.zero_state(),
                smoothing=settings.smoothing,
                drop_policy=settings.drop_policy,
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
        return stream, resumed

    # -- sending ----------------------------------------------------------------------------------
    async def _send(self, message: BaseModel) -> None:
        if self._closed:
            raise _Disconnected
        try:
            async with self._send_lock:
                await self.websocket.send_text(to_text(message))
        except Exception as exc:  # starlette/uvicorn raise several types once the peer is gone
            self._closed = True
            raise _Disconnected from exc

    async def _error(self, code: str, message: str, frame: int | None = None) -> None:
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
        await self._send(ErrorMessage(code=code, message=message, frame=frame))

    async def _close(self, code: int, reason: str = "") -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            if self.websocket.application_state != WebSocketState.DISCONNECTED:
                await self.websocket.close(code, reason)

    async def _refuse(self, code: str, message: str, close_code: int) -> None:
        with contextlib.suppress(_Disconnected):
            await self._error(code, message)
        await self._close(close_code, code)

    # -- receiving --------------------------------------------------------------------------------
    async def _next_message(self) -> Mapping[str, Any] | Outcome:
        """The next data message, or why there is none: disconnect, idle timeout, or drain."""
        if self._drain.is_set():
            return "drain"
        receive = asyncio.create_task(self.websocket.receive())
        drain = asyncio.create_task(self._drain.wait())
        try:
            done, _ = await asyncio.wait(
                {receive, drain},
                timeout=self.settings.idle_timeout_s,
                return_when=asyncio.FIRST_COMPLETED,
            )
        finally:
            drain.cancel()
        if receive not in done:
            receive.cancel()
            with contextlib.suppress(BaseException):
                await receive
            return "drain" if self._drain.is_set() else "idle"
        message: Mapping[str, Any] = receive.result()
        if message["type"] == "websocket.disconnect":
            self._closed = True
            return "disconnect"
        return message

    async def _receive_loop(self) -> Outcome:
        while True:
            if self.stream is not None and self.stream.drop_policy == "none":
                await self.pipeline.wait_for_space(self._drain)
            message = await self._next_message()
            if message in ("drain", "idle"):
                self._enqueue(Control("end", outcome=message))
                return message
            if not isinstance(message, Mapping):
                return "disconnect"
            outcome = await self._handle(message)
            if outcome is not None:
                return outcome

    async def _handle(self, message: Mapping[str, Any]) -> Outcome | None:
        """Handle one received message; returns an outcome when the receiver must stop."""
        data = message.get("bytes")
        outcome: Outcome | None = None
        try:
            if data is not None:
                await self._on_frame(data)
            else:
                outcome = await self._on_text(message.get("text") or "")
            if self._consecutive_errors >= self.settings.max_consecutive_errors:
                raise _Abuse(f"{self._consecutive_errors} bad frames or messages in a row")
        except _Abuse as abuse:
            with contextlib.suppress(_Disconnected):
                await self._error("bad_message", f"{abuse}; closing")
            await self._close(CLOSE_POLICY, "protocol abuse")
            return "abuse"
        return outcome

    async def _on_text(self, text: str) -> Outcome | None:
        """Handle a text message; returns ``"stop"`` after a stop message."""
        if len(text.encode()) > MAX_TEXT_BYTES:
            self._consecutive_errors += 1
            await self._error("too_large", f"text messages are limited to {MAX_TEXT_BYTES} bytes")
            return None
        try:
            parsed = CLIENT_MESSAGE.validate_json(text)
        except ValidationError as exc:
            self._consecutive_errors += 1
            await self._error("bad_message", _validation_text(exc))
            return None
        if isinstance(parsed, StartMessage):
            self._consecutive_errors += 1
            await self._error("bad_message", "start must be the first message of a stream")
        elif isinstance(parsed, MetaMessage):
            self._pending_meta = parsed
        elif isinstance(parsed, ResetMessage):
            self._enqueue(Control("reset"))
        elif isinstance(parsed, ConfigMessage):
            self._enqueue(Control("config", config=parsed))
        elif isinstance(parsed, StopMessage):
            self._enqueue(Control("end", outcome="stop"))
            return "stop"
        return None

    async def _on_frame(self, data: bytes) -> None:
        stream = self._require_stream()
        meta, self._pending_meta = self._pending_meta, None
        item = QueuedFrame(
            stream.next_frame(),
            data,
            None,
            time.perf_counter(),
            meta.seq if meta else None,
            meta.timestamp if meta else None,
        )
        try:
            item.header = check_limits(
                data, self.settings.max_message_bytes, self.settings.max_pixels
            )
        except ImageError as exc:
            item.error, item.data = exc, b""
            self._enqueue(item)
            return
        try:
            victim = self.pipeline.admit(item, stream.drop_policy)
        except QueueFull as exc:
            raise _Abuse(str(exc)) from exc
        if victim is not None:
            stream.record_drop()
            self.metrics.dropped.inc()
            await self._send(DroppedMessage(frame=victim.frame, seq=victim.seq))

    def _enqueue(self, item: QueuedFrame | Control) -> None:
        try:
            self.pipeline.push(item)
        except QueueFull as exc:
            raise _Abuse(str(exc)) from exc

    def _require_stream(self) -> StreamState:
        if self.stream is None:
            raise RuntimeError("no stream is open")
        return self.stream

    # -- processing -------------------------------------------------------------------------------
    def _start_decode(self, item: QueuedFrame) -> None:
        if item.decoded is None and item.error is None and item.header is not None:
            loop = asyncio.get_running_loop()
            engine, header, data = self.context.engine, item.header, item.data
            reduce = self.settings.decode_reduced
            item.decoded = asyncio.ensure_future(
                loop.run_in_executor(
                    self.context.decode_pool,
                    lambda: engine.prepare_encoded(data, header, reduce),
                )
            )

    async def _process(self) -> None:
        try:
            while True:
                item = await self.pipeline.take()
                if isinstance(item, Control):
                    if await self._apply_control(item):
                        return
                    continue
                try:
                    await self._process_frame(item)
                finally:
                    if item is self.pipeline.processing:
                        self.pipeline.finish()
        except _Disconnected:
            return
        except asyncio.CancelledError:
            raise
        except Exception:
            logger.exception("stream processor failed")
            with contextlib.suppress(_Disconnected):
                await self._error("internal", "internal error; the stream is closed")
            await self._close(CLOSE_INTERNAL, "internal error")

    async def _apply_control(self, item: Control) -> bool:
        stream = self._require_stream()
        if item.kind == "reset":
            stream.reset()
            log_event(logger, "reset", stream_id=stream.stream_id, frame=stream.frames_received)
            return False
        if item.kind == "config" and item.config is not None:
            config = item.config
            fields = config.model_fields_set
            intrinsics = config.intrinsics.to_intrinsics() if config.intrinsics else None
            stream.configure(
                smoothing=config.smoothing
                if "smoothing" in fields and config.smoothing is not None
                else UNSET,
                intrinsics=intrinsics if "intrinsics" in fields else UNSET,
                drop_policy=config.drop_policy
                if "drop_policy" in fields and config.drop_policy is not None
                else UNSET,
            )
            await self._send(
                ConfiguredMessage(
                    smoothing=stream.smoothing,
                    intrinsics=IntrinsicsModel.of(stream.intrinsics) if stream.intrinsics else None,
                    drop_policy=stream.drop_policy,
                )
            )
            return False
        # end of stream
        if item.outcome == "stop":
            await self._send(
                StoppedMessage(
                    frames=stream.frames_received,
                    processed=stream.frames_processed,
                    dropped=stream.dropped,
                    errors=stream.errors,
                )
            )
            await self._close(CLOSE_NORMAL, "stopped")
        elif item.outcome == "drain":
            await self._close(CLOSE_GOING_AWAY, "server shutting down")
        elif item.outcome == "idle":
            with contextlib.suppress(_Disconnected):
                await self._error(
                    "idle_timeout",
                    f"no message for {self.settings.idle_timeout_s:g} s; resume with the resume_token",
                )
            await self._close(CLOSE_NORMAL, "idle timeout")
        return True

    async def _process_frame(self, item: QueuedFrame) -> None:
        stream = self._require_stream()
        if item.error is not None:
            self._consecutive_errors += 1
            await self._error(item.error.code, str(item.error), item.frame)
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
        except ImageError as exc:
            self._consecutive_errors += 1
            code = "too_large" if isinstance(exc, ImageTooLarge) else "bad_image"
            await self._error(code, str(exc), item.frame)
            return
        result = await self.context.scheduler.step(prepared.image, stream.recurrent)
        try:
            estimate = stream.observe(item.frame, prepared.fit, result)
        except GeometryError as exc:
            self._consecutive_errors += 1
            await self._error("model_error", f"the model's output is unusable: {exc}", item.frame)
            return
        self._consecutive_errors = 0
        latency_s = time.perf_counter() - item.received_at
        self.metrics.frames.labels(transport="websocket").inc()
        self.metrics.latency.labels(transport="websocket").observe(latency_s)
        await self._send(
            horizon_message(
                estimate,
                latency_ms=latency_s * 1000.0,
                dropped=stream.dropped,
                seq=item.seq,
                timestamp=item.timestamp,
            )
        )


def _validation_text(exc: ValidationError) -> str:
    errors = exc.errors(include_url=False, include_context=False, include_input=False)
    parts = []
    for error in errors[:3]:
        where = ".".join(str(p) for p in error.get("loc", ())) or "message"
        parts.append(f"{where}: {error.get('msg')}")
    return "invalid message: " + "; ".join(parts) if parts else "invalid message"
