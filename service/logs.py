"""Structured logs: one JSON object per line, with the stream id where there is one.

``log_event(logger, "frame_error", stream_id=..., code=...)`` writes
``{"ts": ..., "level": "info", "logger": ..., "event": "frame_error", "stream_id": ..., "code": ...}``.
API keys never reach a log: :class:`RedactTokens` masks ``token=`` in every message (uvicorn logs
websocket URLs with their query string).

Logging never blocks the event loop: a record is formatted where it is logged and put on a bounded
queue without waiting (:class:`DroppingQueueHandler`); one daemon thread (:class:`LogWriter`)
writes the lines to stderr. If nobody reads stderr (a full pipe), only that thread waits; once the
queue is full further records are dropped and counted, and the service keeps answering.

Native libraries write to file descriptor 2 themselves (libpng's ``libpng error: IDAT: CRC error``
from a corrupt frame, in a decode thread). With ``capture_native=True`` the writer points fd 2 at a
pipe of its own, which another daemon thread drains into the same queue (as ``"logger": "stderr"``
lines), so those writes cannot block either; :meth:`LogWriter.stop` gives fd 2 back.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import re
import sys
import threading
import time
from typing import IO, Any

_TOKEN = re.compile(r"([?&]token=)[^&\s\"']+")
_FIELDS = "horizon_fields"


class RedactTokens(logging.Filter):
    """Replace the value of any ``token=`` query parameter in a record's message with ``***``."""

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if "token=" in message:
            record.msg = _TOKEN.sub(r"\1***", message)
            record.args = None
        return True


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        obj: dict[str, Any] = {
            "ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
            + f".{int(record.msecs):03d}Z",
            "level": record.levelname.lower(),
            "logger": record.name,
        }
        fields = getattr(record, _FIELDS, None)
        if isinstance(fields, dict):
            obj.update(fields)
        else:
            obj["message"] = record.getMessage()
        if record.exc_info:
            obj["exception"] = self.formatException(record.exc_info)
        return json.dumps(obj, default=str)


def log_event(logger: logging.Logger, event: str, level: int = logging.INFO, **fields: Any) -> None:
    """Log one structured event (fields must not contain secrets)."""
    if logger.isEnabledFor(level):
        logger.log(level, "%s %s", event, fields, extra={_FIELDS: {"event": event, **fields}})


class DroppingQueueHandler(logging.Handler):
    """Formats a record in the caller's thread and queues the line without ever waiting.

    Attributes:
        dropped: records lost because the queue was full (the writer could not keep up).
    """

    def __init__(self, lines: queue.Queue[str | None]) -> None:
        super().__init__()
        self.lines = lines
        self.dropped = 0

    def emit(self, record: logging.LogRecord) -> None:
        try:
            line = self.format(record)
        except Exception:
            self.handleError(record)
            return
        try:
            self.lines.put_nowait(line)
        except queue.Full:
            self.dropped += 1


class LogWriter:
    """The one thread that writes queued log lines to stderr.

    Args:
        stream: where lines go (default: stderr as it was when the writer started). A blocked
            write blocks only this thread.
        capacity: lines queued at most; more are dropped by :class:`DroppingQueueHandler`.
        capture_native: also take over file descriptor 2 (see the module docstring).
        json_lines: how captured native lines are written (JSON objects or plain).
    """

    def __init__(
        self,
        stream: IO[str] | None = None,
        capacity: int = 10_000,
        capture_native: bool = False,
        json_lines: bool = True,
    ) -> None:
        self.lines: queue.Queue[str | None] = queue.Queue(maxsize=capacity)
        self.handler = DroppingQueueHandler(self.lines)
        self._saved_fd: int | None = None
        self._native: threading.Thread | None = None
        if capture_native and stream is None:
            sys.stderr.flush()
            self._saved_fd = os.dup(2)
            stream = open(self._saved_fd, "w", buffering=1, errors="replace", closefd=False)  # noqa: SIM115
            read_end, write_end = os.pipe()
            os.dup2(write_end, 2)
            os.close(write_end)
            self._native = threading.Thread(
                target=self._drain_native,
                args=(read_end, json_lines),
                name="horizon-log-native",
                daemon=True,
            )
            self._native.start()
        self.stream = stream
        self._thread = threading.Thread(target=self._write, name="horizon-log-writer", daemon=True)
        self._thread.start()

    def _drain_native(self, fd: int, json_lines: bool) -> None:
        with open(fd, "rb", buffering=0) as pipe:
            pending = b""
            while chunk := pipe.read(65536):
                *complete, pending = (pending + chunk).split(b"\n")
                for raw in complete:
                    text = raw.decode(errors="replace").rstrip()
                    if not text:
                        continue
                    line = (
                        json.dumps({"ts": _timestamp(time.time()), "level": "warning",
                                    "logger": "stderr", "message": text})
                        if json_lines
                        else text
                    )  # fmt: skip
                    try:
                        self.lines.put_nowait(line)
                    except queue.Full:
                        self.handler.dropped += 1

    def _write(self) -> None:
        while True:
            line = self.lines.get()
            if line is None:
                return
            stream = self.stream or sys.stderr
            try:
                stream.write(line + "\n")
                stream.flush()
            except Exception:  # a closed or broken stderr must not end the service
                continue

    def stop(self, timeout_s: float = 1.0) -> None:
        """Give fd 2 back, write what is queued (waiting at most ``timeout_s``), end the thread."""
        if self._saved_fd is not None:
            # Restoring fd 2 closes the pipe's only write end: the drain thread reads what is
            # left, then sees the end of the pipe.
            sys.stderr.flush()
            os.dup2(self._saved_fd, 2)
            self._saved_fd = None
            if self._native is not None:
                self._native.join(timeout_s)
        try:
            self.lines.put(None, timeout=timeout_s)
        except queue.Full:
            return
        self._thread.join(timeout_s)


def _timestamp(created: float) -> str:
    return (
        time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(created))
        + f".{int(created * 1000) % 1000:03d}Z"
    )


_writer: LogWriter | None = None


def configure_logging(
    level: str = "info", json_lines: bool = True, capture_native: bool = False
) -> LogWriter:
    """Send ``service``/``uvicorn`` logs to stderr through one writer thread, as JSON lines when asked.

    Args:
        level: the loggers' level.
        json_lines: one JSON object per line (else plain text).
        capture_native: route file descriptor 2 through the writer too (``horizon serve`` does).

    Returns the :class:`LogWriter` (a second call replaces the first's).
    """
    global _writer
    if _writer is not None:
        _writer.stop(0.1)
    writer = _writer = LogWriter(capture_native=capture_native, json_lines=json_lines)
    handler = writer.handler
    handler.addFilter(RedactTokens())
    if json_lines:
        handler.setFormatter(JsonFormatter())
    else:
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s %(message)s"))
    for name in ("service", "uvicorn", "uvicorn.error", "uvicorn.access"):
        logger = logging.getLogger(name)
        logger.handlers = [handler]
        logger.propagate = False
        logger.setLevel(level.upper())
        logger.addFilter(RedactTokens())
    return writer
