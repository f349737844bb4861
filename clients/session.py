"""One stream to the service's websocket: pipelined frames, in-order results, reconnect and resume.

The protocol is the service's (``docs/service.md``): a ``start`` message answered by ``started`` (with
the ``stream_id`` and ``resume_token`` to resume with), then for each frame a ``meta`` text message
carrying the client's ``seq`` followed by the JPEG bytes; the service answers each frame with one
``horizon`` (or ``dropped``, or ``error``) message.

:class:`StreamSession` keeps at most ``window`` frames unanswered, so encoding, the network and the
model overlap without an unbounded queue. When the connection drops it reconnects (with exponential
back-off) and sends ``start`` with the stream's ``stream_id`` and ``resume_token``, so the service
continues the stream's recurrent state and frame numbering; the frames that were unanswered when the
connection dropped are sent again (a frame the service had already taken in before the drop is then
seen twice: at-least-once delivery). Results reach the caller in frame order.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import cv2
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidStatus

from clients.results import FrameResult, StreamSummary
from clients.sources import Frame
from horizon.geometry import Intrinsics

log = logging.getLogger(__name__)

# Close codes after which reconnecting cannot help.
FATAL_CLOSE_CODES = {
    1008: "policy violation (bad API key or protocol abuse)",
    1003: "unsupported data",
}
# Refusals of a start worth retrying (with back-off): the server is full, or it has not yet noticed
# that the stream's previous connection is gone.
RETRY_CODES = {"overloaded", "stream_busy"}


class StreamError(RuntimeError):
    """The stream cannot go on (refused, unauthorised, or the service stayed unreachable)."""


@dataclass(frozen=True)
class SessionOptions:
    """How to talk to the service.

    Attributes:
        url: the websocket URL, e.g. ``ws://127.0.0.1:8000/v1/stream``.
        api_key: sent as ``Authorization: Bearer KEY`` when set.
        intrinsics: the camera's intrinsics in the sent images' pixels (the service's default
            otherwise).
        smoothing: the service's exponential smoothing alpha for this stream (its default if None).
        calibration: the ``start`` message's ``calibration`` option, e.g. ``{"enabled": False}``
            or ``{"time_constant_frames": 100, "mount": {"roll_deg": 1, "pitch_deg": -2,
            "sd_deg": 0.5}}`` (None: the service's default). Sent when a stream starts, never
            when it resumes (a resumed stream keeps its mount estimate).
        drop_policy: ``"none"`` (every frame answered; the socket slows the client) or ``"latest"``
            (the service drops the oldest waiting frame when behind); None: the service's default.
        window: most frames sent but unanswered.
        jpeg_quality: OpenCV JPEG quality, 1-100.
        fps: send at most this many frames per second (None: as fast as the window allows).
        max_reconnects: consecutive failed connection attempts before giving up.
        reconnect_delay_s: first back-off delay; doubles per failed attempt, at most 5 s.
        answer_timeout_s: a connection that answers nothing for this long is dropped and redone.
    """

    url: str = "ws://127.0.0.1:8000/v1/stream"
    api_key: str | None = None
    intrinsics: Intrinsics | None = None
    smoothing: float | None = None
    calibration: dict[str, Any] | None = None
    drop_policy: str | None = None
    window: int = 2
    jpeg_quality: int = 90
    fps: float | None = None
    max_reconnects: int = 5
    reconnect_delay_s: float = 0.25
    answer_timeout_s: float = 30.0
    open_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ValueError(f"window must be at least 1, got {self.window}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100, got {self.jpeg_quality}")
        if self.drop_policy not in (None, "none", "latest"):
            raise ValueError(f"drop_policy must be 'none' or 'latest', got {self.drop_policy!r}")


@dataclass
class _Pending:
    frame: Frame
    data: bytes
    sent_at: float = 0.0


@dataclass
class _Connection:
    """Bookkeeping of one websocket connection: which seqs it carried, in order."""

    sent: list[int] = field(default_factory=list)
    position: dict[int, int] = field(default_factory=dict)
    base: int | None = None  # the service's frame number of this connection's first frame

    def record(self, seq: int) -> None:
        self.position[seq] = len(self.sent)
        self.sent.append(seq)

    def seq_of_frame(self, frame: int) -> int | None:
        if self.base is None:
            return None
        k = frame - self.base
        return self.sent[k] if 0 <= k < len(self.sent) else None


class _Stalled(Exception):
    """The service answered nothing for too long."""


def encode_jpeg(image: Any, quality: int) -> bytes:
    """JPEG bytes of a BGR image."""
    ok, buffer = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise StreamError("OpenCV could not JPEG-encode a frame")
    return bytes(buffer.tobytes())


class StreamSession:
    """Stream frames to the service and collect one :class:`FrameResult` per frame.

    Args:
        options: connection and pipelining settings.
        on_result: called with ``(frame, result)`` for every frame, in frame order.
    """

    def __init__(
        self,
        options: SessionOptions,
        on_result: Callable[[Frame, FrameResult], None] | None = None,
    ) -> None:
        self.options = options
        self.on_result = on_result
        self.summary = StreamSummary()
        self.model: dict[str, Any] = {}
        self.stream_id: str | None = None
        self.resume_token: str | None = None
        self._unanswered: OrderedDict[int, _Pending] = OrderedDict()
        self._done: dict[int, tuple[Frame, FrameResult]] = {}
        self._next_emit = 0
        self._next_seq = 0
        self._frames: Iterator[Frame] = iter(())
        self._exhausted = False
        self._changed = asyncio.Condition()
        self._pace_start = 0.0
        self._reading: asyncio.Future[tuple[Frame, bytes] | None] | None = None
        self._failures = 0

    # -- public -----------------------------------------------------------------------------------
    def run(self, frames: Iterable[Frame]) -> StreamSummary:
        """Stream every frame (blocking); returns the summary."""
        return asyncio.run(self.stream(frames))

    async def stream(self, frames: Iterable[Frame]) -> StreamSummary:
        """Stream every frame; returns the summary once every frame has a result."""
        self._frames = iter(frames)
        start = time.monotonic()
        self._pace_start = start
        self._failures = 0
        try:
            while True:
                try:
                    if await self._connection():
                        break
                except StreamError:
                    raise
                except (ConnectionClosed, OSError, TimeoutError, InvalidHandshake, _Stalled) as exc:
                    self._check_fatal(exc)
                    # Consecutive failures: a connection that got as far as `started` resets it.
                    self._failures += 1
                    failures = self._failures
                    if failures > self.options.max_reconnects:
                        raise StreamError(
                            f"{self.options.url}: gave up after {failures} failed connection "
                            f"attempts ({type(exc).__name__}: {exc})"
                        ) from exc
                    delay = min(5.0, self.options.reconnect_delay_s * 2 ** (failures - 1))
                    log.info("connection lost (%s); reconnecting in %.2f s", exc, delay)
                    await asyncio.sleep(delay)
                self.summary.reconnects += 1
        finally:
            self.summary.duration_s = time.monotonic() - start
        return self.summary

    # -- one connection ---------------------------------------------------------------------------
    def _headers(self) -> dict[str, str]:
        if self.options.api_key:
            return {"Authorization": f"Bearer {self.options.api_key}"}
        return {}

    def _start_message(self) -> dict[str, Any]:
        message: dict[str, Any] = {"type": "start"}
        if self.stream_id is not None and self.resume_token is not None:
            message["stream_id"] = self.stream_id
            message["resume_token"] = self.resume_token
        elif self.options.calibration is not None:
            message["calibration"] = self.options.calibration
        k = self.options.intrinsics
        if k is not None:
            message["intrinsics"] = {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}
        if self.options.smoothing is not None:
            message["smoothing"] = self.options.smoothing
        if self.options.drop_policy is not None:
            message["drop_policy"] = self.options.drop_policy
        return message

    async def _connection(self) -> bool:
        """Run one connection; True when the stream finished, False to reconnect."""
        async with connect(
            self.options.url,
            additional_headers=self._headers(),
            open_timeout=self.options.open_timeout_s,
            max_size=None,
            compression=None,  # JPEG does not deflate; compressing costs CPU for nothing
        ) as ws:
            conn = _Connection(base=await self._handshake(ws))
            sender = asyncio.create_task(self._send_all(ws, conn))
            receiver = asyncio.create_task(self._receive_all(ws, conn))
            done, _ = await asyncio.wait({sender, receiver}, return_when=asyncio.FIRST_EXCEPTION)
            if receiver in done and receiver.exception() is None:
                sender.cancel()
                await asyncio.gather(sender, return_exceptions=True)
                return bool(receiver.result())
            for task in (sender, receiver):
                task.cancel()
            results = await asyncio.gather(sender, receiver, return_exceptions=True)
            for result in results:
                if isinstance(result, BaseException) and not isinstance(
                    result, asyncio.CancelledError
                ):
                    raise result
            return False

    async def _handshake(self, ws: ClientConnection) -> int | None:
        """Send ``start``, wait for ``started``; returns the service's number for the next frame."""
        resuming = self.stream_id is not None
        await ws.send(json.dumps(self._start_message()))
        while True:
            raw = await asyncio.wait_for(ws.recv(), self.options.answer_timeout_s)
            if isinstance(raw, bytes):
                continue
            message = json.loads(raw)
            kind = message.get("type")
            if kind == "started":
                break
            if kind == "error":
                code = message.get("code")
                if code in RETRY_CODES:
                    raise _Stalled(f"{code}: {message.get('message')}")
                if resuming and code == "resume_failed":
                    # The stream expired on the service: start a fresh one on a new connection.
                    log.warning("resume refused (%s); starting a new stream", message)
                    self.stream_id = self.resume_token = None
                    raise _Stalled(f"resume refused: {message.get('message')}")
                raise StreamError(
                    f"{self.options.url}: the service refused the stream: "
                    f"{code}: {message.get('message')}"
                )
        self._failures = 0
        if resuming and message.get("stream_id") == self.stream_id:
            self.summary.resumed += 1
        elif resuming:
            log.warning("the service started a new stream instead of resuming %s", self.stream_id)
        self.stream_id = str(message.get("stream_id"))
        self.resume_token = message.get("resume_token")
        self.summary.stream_id = self.stream_id
        self.model = dict(message.get("model") or {})
        next_frame = message.get("next_frame")
        return next_frame if isinstance(next_frame, int) else None

    async def _send_frame(self, ws: ClientConnection, conn: _Connection, seq: int) -> None:
        pending = self._unanswered[seq]
        meta: dict[str, Any] = {"type": "meta", "seq": seq}
        if pending.frame.timestamp_s is not None:
            meta["timestamp"] = pending.frame.timestamp_s
        conn.record(seq)
        pending.sent_at = time.monotonic()
        await ws.send(json.dumps(meta))
        await ws.send(pending.data)

    def _read_next(self) -> tuple[Frame, bytes] | None:
        frame = next(self._frames, None)
        if frame is None:
            return None
        return frame, encode_jpeg(frame.image, self.options.jpeg_quality)

    async def _send_all(self, ws: ClientConnection, conn: _Connection) -> None:
        for seq in list(self._unanswered):  # what the last connection left unanswered
            await self._send_frame(ws, conn, seq)
        while not self._exhausted:
            async with self._changed:
                await self._changed.wait_for(lambda: len(self._unanswered) < self.options.window)
            if self.options.fps:
                due = self._pace_start + self._next_seq / self.options.fps
                await asyncio.sleep(max(0.0, due - time.monotonic()))
            if self._reading is None:
                self._reading = asyncio.ensure_future(asyncio.to_thread(self._read_next))
            # Shielded: a connection dropped mid-read leaves the frame to the next connection.
            item = await asyncio.shield(self._reading)
            self._reading = None
            if item is None:
                self._exhausted = True
                break
            seq = self._next_seq
            self._next_seq += 1
            self._unanswered[seq] = _Pending(item[0], item[1])
            self.summary.sent += 1
            await self._send_frame(ws, conn, seq)
        async with self._changed:
            await self._changed.wait_for(lambda: not self._unanswered)
        await ws.send(json.dumps({"type": "stop"}))

    async def _receive_all(self, ws: ClientConnection, conn: _Connection) -> bool:
        while True:
            try:
                raw = await asyncio.wait_for(ws.recv(), self.options.answer_timeout_s)
            except TimeoutError as exc:
                if self._unanswered:
                    raise _Stalled(f"no answer for {self.options.answer_timeout_s} s") from exc
                continue
            except ConnectionClosed as exc:
                if self._exhausted and not self._unanswered:
                    return True  # everything answered; the stop's reply was lost with the socket
                raise exc
            if isinstance(raw, bytes):
                continue
            message = json.loads(raw)
            kind = message.get("type")
            if kind == "stopped":
                return True
            await self._handle(message, conn)

    async def _handle(self, message: dict[str, Any], conn: _Connection) -> None:
        kind = message.get("type")
        seq = message.get("seq")
        frame_number = message.get("frame")
        if kind == "horizon" and isinstance(seq, int) and isinstance(frame_number, int):
            position = conn.position.get(seq)
            if position is not None:
                conn.base = frame_number - position
        if not isinstance(seq, int) and isinstance(frame_number, int):
            seq = conn.seq_of_frame(frame_number)
        if kind == "horizon":
            status = "ok"
        elif kind == "dropped":
            status = "dropped"
        elif kind == "error":
            if message.get("code") == "unauthorized":
                raise StreamError(f"{self.options.url}: unauthorized: {message.get('message')}")
            status = "error"
            log.warning("service error: %s", message)
        else:
            return
        if not isinstance(seq, int) or seq not in self._unanswered:
            if status == "error":
                self.summary.errors += 1
            return  # a duplicate of a re-sent frame, or an error about no frame in particular
        pending = self._unanswered.pop(seq)
        rtt_ms = (time.monotonic() - pending.sent_at) * 1000.0
        result = FrameResult(seq, pending.frame.index, status, message, rtt_ms)
        if status == "ok":
            self.summary.answered += 1
            self.summary.rtt_ms.append(rtt_ms)
            if result.server_latency_ms is not None:
                self.summary.server_latency_ms.append(result.server_latency_ms)
        elif status == "dropped":
            self.summary.dropped += 1
        else:
            self.summary.errors += 1
        self._done[seq] = (pending.frame, result)
        while self._next_emit in self._done:
            frame, emitted = self._done.pop(self._next_emit)
            self._next_emit += 1
            if self.on_result is not None:
                self.on_result(frame, emitted)
        async with self._changed:
            self._changed.notify_all()

    def _check_fatal(self, exc: BaseException) -> None:
        if isinstance(exc, InvalidStatus):
            status = exc.response.status_code
            if status in (401, 403):
                raise StreamError(
                    f"{self.options.url}: HTTP {status}: the service needs a valid API key "
                    "(--api-key KEY)"
                ) from exc
            if 400 <= status < 500:
                raise StreamError(f"{self.options.url}: HTTP {status}: {exc}") from exc
        if isinstance(exc, ConnectionClosed) and exc.rcvd is not None:
            reason = FATAL_CLOSE_CODES.get(exc.rcvd.code)
            if reason is not None:
                raise StreamError(
                    f"{self.options.url}: the service closed the stream with {exc.rcvd.code} "
                    f"({reason}): {exc.rcvd.reason}"
                ) from exc
