"""A websocket client on a bare TCP socket, for the fault tests: it can stop mid-frame, never read,
or vanish without a close handshake, which a well-behaved client library will not do.
"""

from __future__ import annotations

import base64
import json
import os
import socket
import struct
from typing import Any

OP_TEXT, OP_BINARY, OP_CLOSE = 0x1, 0x2, 0x8


def frame_bytes(opcode: int, payload: bytes) -> bytes:
    """One final, masked client frame (RFC 6455 section 5.2)."""
    head = bytes([0x80 | opcode])
    length = len(payload)
    if length < 126:
        head += bytes([0x80 | length])
    elif length < 1 << 16:
        head += bytes([0x80 | 126]) + struct.pack(">H", length)
    else:
        head += bytes([0x80 | 127]) + struct.pack(">Q", length)
    mask = os.urandom(4)
    body = bytes(b ^ mask[i % 4] for i, b in enumerate(payload[:256])) if length <= 256 else None
    if body is None:
        import numpy as np

        data = np.frombuffer(payload, dtype=np.uint8)
        key = np.frombuffer(mask * (length // 4 + 1), dtype=np.uint8)[:length]
        body = (data ^ key).tobytes()
    return head + mask + body


class RawWebsocket:
    """A connected, handshaken websocket on a plain socket (a context manager).

    Args:
        port: the server's loopback port.
        receive_buffer: ``SO_RCVBUF`` in bytes (small: the server's sends block sooner).
    """

    def __init__(self, port: int, path: str = "/v1/stream", receive_buffer: int | None = None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if receive_buffer is not None:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
        self.sock.settimeout(30)
        self.sock.connect(("127.0.0.1", port))
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        )
        self.sock.sendall(request.encode())
        response = b""
        while b"\r\n\r\n" not in response:
            chunk = self.sock.recv(1)
            if not chunk:
                raise ConnectionError("the server closed during the handshake")
            response += chunk
        if b" 101 " not in response.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"handshake refused: {response!r}")

    def send_text(self, obj: Any) -> None:
        self.sock.sendall(frame_bytes(OP_TEXT, json.dumps(obj).encode()))

    def send_binary(self, data: bytes) -> None:
        self.sock.sendall(frame_bytes(OP_BINARY, data))

    def send_partial_binary(self, data: bytes, fraction: float) -> None:
        """Send the start of a binary frame: its header and ``fraction`` of its payload."""
        whole = frame_bytes(OP_BINARY, data)
        self.sock.sendall(whole[: int(len(whole) * fraction)])

    def receive_text(self) -> Any:
        """Read one unfragmented, unmasked server text frame and decode its JSON."""
        first, second = self._exactly(2)
        length = second & 0x7F
        if length == 126:
            (length,) = struct.unpack(">H", self._exactly(2))
        elif length == 127:
            (length,) = struct.unpack(">Q", self._exactly(8))
        payload = self._exactly(length)
        if first & 0x0F != OP_TEXT:
            raise ConnectionError(f"expected a text frame, got opcode {first & 0x0F}")
        return json.loads(payload)

    def _exactly(self, count: int) -> bytes:
        data = b""
        while len(data) < count:
            chunk = self.sock.recv(count - len(data))
            if not chunk:
                raise ConnectionError("the server closed the connection")
            data += chunk
        return data

    def vanish(self) -> None:
        """Close with a TCP reset: no close frame, no FIN handshake."""
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        self.sock.close()

    def __enter__(self) -> RawWebsocket:
        return self

    def __exit__(self, *exc: object) -> None:
        self.sock.close()
