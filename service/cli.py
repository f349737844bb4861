"""``horizon serve``: run the streaming service with uvicorn.

Every option is also a setting from the environment (``HORIZON_MODEL``, ``HORIZON_HOST``,
``HORIZON_PORT``, ...; see :class:`service.settings.Settings`); options given here win.
"""

from __future__ import annotations

import argparse
import socket
import sys
from typing import Any

import uvicorn
from fastapi import FastAPI
from pydantic import ValidationError

from service.app import create_app
from service.context import ServiceContext
from service.engine import ModelError
from service.logs import configure_logging
from service.settings import Settings


class DrainingServer(uvicorn.Server):
    """uvicorn, but shutdown first drains the streams (answer received frames, close with 1001).

    Plain uvicorn closes open websockets with 1012 at once; this stops accepting connections, asks
    every stream to finish what it has received, and only then lets uvicorn shut down.
    """

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        for server in self.servers:
            server.close()
        app: Any = self.config.loaded_app if self.config.loaded else self.config.app
        context = _find_context(app)
        if context is not None:
            await context.drain(context.settings.shutdown_grace_s)
        await super().shutdown(sockets)


def _find_context(app: Any) -> ServiceContext | None:
    # uvicorn wraps the app in middleware; walk down to the FastAPI instance.
    for _ in range(8):
        if isinstance(app, FastAPI):
            context = getattr(app.state, "context", None)
            return context if isinstance(context, ServiceContext) else None
        app = getattr(app, "app", None)
        if app is None:
            return None
    return None


def uvicorn_config(app: FastAPI, settings: Settings, **overrides: Any) -> uvicorn.Config:
    """The uvicorn configuration the service runs with.

    Websocket messages up to twice ``max_message_bytes`` are read and answered with ``too_large``;
    larger ones make uvicorn close the connection with 1009. Per-message deflate is off.
    """
    options: dict[str, Any] = {
        "host": settings.host,
        "port": settings.port,
        "ws_max_size": 2 * settings.max_message_bytes,
        # Frames are already compressed; deflating them costs ~90 ms per 600 KB PNG for nothing.
        "ws_per_message_deflate": False,
        "log_config": None,
        "access_log": False,
        "lifespan": "on",
        "timeout_graceful_shutdown": settings.shutdown_grace_s + 5.0,
    }
    options.update(overrides)
    return uvicorn.Config(app, **options)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="horizon serve", description="Run the horizon streaming service (websocket + REST)."
    )
    parser.add_argument("--model", help="ONNX model (default: models/default.onnx, HORIZON_MODEL)")
    parser.add_argument("--host", help="address to bind (default 127.0.0.1, HORIZON_HOST)")
    parser.add_argument("--port", type=int, help="port (default 8000, HORIZON_PORT)")
    parser.add_argument("--log-level", help="debug, info, warning (HORIZON_LOG_LEVEL)")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    overrides = {
        key: value
        for key, value in (
            ("model", args.model),
            ("host", args.host),
            ("port", args.port),
            ("log_level", args.log_level),
        )
        if value is not None
    }
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        print(f"horizon serve: invalid settings:\n{exc}", file=sys.stderr)
        return 2
    writer = configure_logging(settings.log_level, settings.log_json, capture_native=True)
    try:
        try:
            app = create_app(settings)
        except ModelError as exc:
            print(f"horizon serve: {exc}", file=sys.stderr)
            return 2
        DrainingServer(uvicorn_config(app, settings)).run()
    finally:
        writer.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
