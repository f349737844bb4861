"""What the halves of a websocket connection share: the session's interface and ``Disconnected``.

:class:`~service.session.StreamSession` serves one connection; its receiving half
(:mod:`service.receiver`) and its control messages (:mod:`service.controls`) see it only through
:class:`SocketSession`, so the arrows point one way: ``session`` imports ``receiver`` and
``controls``, and both import this module, never ``session``.
"""

from __future__ import annotations

import asyncio
from typing import Protocol

from pydantic import BaseModel
from starlette.websockets import WebSocket

from service.metrics import ServiceMetrics
from service.pipeline import FramePipeline
from service.settings import Settings
from service.stream import StreamState


class Disconnected(Exception):
    """The client is gone."""


class SocketSession(Protocol):
    """The parts of one websocket connection that its receiver and control messages use.

    Attributes:
        settings: the service's settings.
        metrics: the service's metrics.
        websocket: the connection.
        stream: the stream once opened (None before).
        pipeline: the stream's ordered queue of frames and control messages.
        drain_event: set when the server shuts down.
        consecutive_errors: bad frames or messages in a row (closing with 1008 at the limit).
        closed: True once the socket is closed or the peer is gone.
    """

    settings: Settings
    metrics: ServiceMetrics
    websocket: WebSocket
    stream: StreamState | None
    pipeline: FramePipeline
    drain_event: asyncio.Event
    consecutive_errors: int
    closed: bool

    async def send(self, message: BaseModel) -> None:
        """Send one message; raises :class:`Disconnected` when the peer is gone."""
        ...

    async def error(self, code: str, message: str, frame: int | None = None) -> None:
        """Send an ``error`` message (and count it against the frame when given)."""
        ...

    async def close(self, code: int, reason: str = "") -> None:
        """Close the socket with ``code`` (once)."""
        ...

    def require_stream(self) -> StreamState:
        """The open stream; raises RuntimeError before one is open."""
        ...
