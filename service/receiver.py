"""Reading one stream's websocket: frames numbered and header-checked, backpressure, control
messages, all put in order into the stream's :class:`~service.pipeline.FramePipeline`.

The receiver never decodes or runs the model (the session's processor does); under ``latest`` it
answers ``dropped`` at once for the frame a newer one replaces, under ``none`` it stops reading
until a frame is answered, so TCP flow control slows the client.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Mapping
from typing import Any

from pydantic import ValidationError

from service.connection import Disconnected, SocketSession
from service.images import ImageError, check_limits
from service.pipeline import Control, Outcome, QueuedFrame, QueueFull
from service.protocol import (
    CLIENT_MESSAGE,
    ConfigMessage,
    DroppedMessage,
    MetaMessage,
    ResetMessage,
    StartMessage,
    StopMessage,
)
from service.registry import CLOSE_POLICY

MAX_TEXT_BYTES = 64 * 1024


class Abuse(Exception):
    """The client breaks the protocol badly enough to be closed with 1008."""


class Receiver:
    """The receiving half of a :class:`~service.session.StreamSession` (seen as a
    :class:`~service.connection.SocketSession`)."""

    def __init__(self, session: SocketSession) -> None:
        self.session = session
        self.pending_meta: MetaMessage | None = None

    async def next_message(self) -> Mapping[str, Any] | Outcome:
        """The next data message, or why there is none: disconnect, idle timeout, or drain."""
        if self.session.drain_event.is_set():
            return "drain"
        receive = asyncio.create_task(self.session.websocket.receive())
        drain = asyncio.create_task(self.session.drain_event.wait())
        try:
            done, _ = await asyncio.wait(
                {receive, drain},
                timeout=self.session.settings.idle_timeout_s,
                return_when=asyncio.FIRST_COMPLETED,
            )
        finally:
            drain.cancel()
        if receive not in done:
            receive.cancel()
            with contextlib.suppress(BaseException):
                await receive
            return "drain" if self.session.drain_event.is_set() else "idle"
        message: Mapping[str, Any] = receive.result()
        if message["type"] == "websocket.disconnect":
            self.session.closed = True
            return "disconnect"
        return message

    async def loop(self) -> Outcome:
        while True:
            if self.session.stream is not None and self.session.stream.drop_policy == "none":
                await self.session.pipeline.wait_for_space(self.session.drain_event)
            message = await self.next_message()
            if message in ("drain", "idle"):
                self.enqueue(Control("end", outcome=message))
                return message
            if not isinstance(message, Mapping):
                return "disconnect"
            outcome = await self.handle(message)
            if outcome is not None:
                return outcome

    async def handle(self, message: Mapping[str, Any]) -> Outcome | None:
        """Handle one received message; returns an outcome when the receiver must stop."""
        data = message.get("bytes")
        outcome: Outcome | None = None
        try:
            if data is not None:
                await self._on_frame(data)
            else:
                outcome = await self._on_text(message.get("text") or "")
            if self.session.consecutive_errors >= self.session.settings.max_consecutive_errors:
                raise Abuse(f"{self.session.consecutive_errors} bad frames or messages in a row")
        except Abuse as abuse:
            with contextlib.suppress(Disconnected):
                await self.session.error("bad_message", f"{abuse}; closing")
            await self.session.close(CLOSE_POLICY, "protocol abuse")
            return "abuse"
        return outcome

    async def _on_text(self, text: str) -> Outcome | None:
        """Handle a text message; returns ``"stop"`` after a stop message."""
        if len(text.encode()) > MAX_TEXT_BYTES:
            self.session.consecutive_errors += 1
            await self.session.error(
                "too_large", f"text messages are limited to {MAX_TEXT_BYTES} bytes"
            )
            return None
        try:
            parsed = CLIENT_MESSAGE.validate_json(text)
        except ValidationError as exc:
            self.session.consecutive_errors += 1
            await self.session.error("bad_message", validation_text(exc))
            return None
        if isinstance(parsed, StartMessage):
            self.session.consecutive_errors += 1
            await self.session.error("bad_message", "start must be the first message of a stream")
        elif isinstance(parsed, MetaMessage):
            self.pending_meta = parsed
        elif isinstance(parsed, ResetMessage):
            self.enqueue(Control("reset"))
        elif isinstance(parsed, ConfigMessage):
            self.enqueue(Control("config", config=parsed))
        elif isinstance(parsed, StopMessage):
            self.enqueue(Control("end", outcome="stop"))
            return "stop"
        return None

    async def _on_frame(self, data: bytes) -> None:
        stream = self.session.require_stream()
        meta, self.pending_meta = self.pending_meta, None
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
                data, self.session.settings.max_message_bytes, self.session.settings.max_pixels
            )
        except ImageError as exc:
            item.error, item.data = exc, b""
            self.enqueue(item)
            return
        try:
            victim = self.session.pipeline.admit(item, stream.drop_policy)
        except QueueFull as exc:
            raise Abuse(str(exc)) from exc
        if victim is not None:
            stream.record_drop()
            self.session.metrics.dropped.inc()
            await self.session.send(DroppedMessage(frame=victim.frame, seq=victim.seq))

    def enqueue(self, item: QueuedFrame | Control) -> None:
        try:
            self.session.pipeline.push(item)
        except QueueFull as exc:
            raise Abuse(str(exc)) from exc


def validation_text(exc: ValidationError) -> str:
    """A short, client-facing summary of a message's validation errors."""
    errors = exc.errors(include_url=False, include_context=False, include_input=False)
    parts = []
    for error in errors[:3]:
        where = ".".join(str(p) for p in error.get("loc", ())) or "message"
        parts.append(f"{where}: {error.get('msg')}")
    return "invalid message: " + "; ".join(parts) if parts else "invalid message"
