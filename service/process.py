"""``horizon serve`` as a child process on a free loopback port: for the demo, benchmarks and tests.

:class:`ServiceProcess` starts the real service (the same command a user runs), waits until
``/readyz`` answers 200 (the model is loaded), and stops it with SIGTERM, which drains open streams
before exiting (see :mod:`service.cli`). The service's output goes to a log file, never to a pipe
that nobody reads (a full pipe would stall the server). Only the standard library is used here.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path
from types import TracebackType
from typing import Any

LOOPBACK = "127.0.0.1"


class ServiceStartError(RuntimeError):
    """The service exited or did not become ready; the message ends with its log's tail."""


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    with socket.socket() as sock:
        sock.bind((LOOPBACK, 0))
        return int(sock.getsockname()[1])


class ServiceProcess:
    """The service in a subprocess (a context manager).

    Args:
        model: the ONNX model file to serve.
        env: extra settings, e.g. ``{"HORIZON_API_KEYS": "k1"}`` (see :class:`service.settings.Settings`).
        log_path: where the service's output goes (default: a temporary file, deleted on stop).
        threads: onnxruntime intra-op threads (0: the service's default).
        ready_timeout_s: how long to wait for ``/readyz``.
        cwd: where the command runs (default: here); ``bench/load.py`` points it at another
            checkout to compare two versions of the service side by side.
    """

    def __init__(
        self,
        model: str | os.PathLike[str],
        env: dict[str, str] | None = None,
        *,
        log_path: str | os.PathLike[str] | None = None,
        threads: int = 0,
        ready_timeout_s: float = 90.0,
        cwd: str | os.PathLike[str] | None = None,
    ) -> None:
        self.model = Path(model)
        self.port = free_port()
        self.environment = {**os.environ, "HORIZON_LOG_LEVEL": "warning"}
        if threads:
            self.environment["HORIZON_INTRA_OP_THREADS"] = str(threads)
        self.environment.update(env or {})
        self.log_path = Path(log_path) if log_path is not None else None
        self.ready_timeout_s = ready_timeout_s
        self.cwd = cwd
        self.process: subprocess.Popen[bytes] | None = None
        self._temporary_log: Path | None = None

    @property
    def http_url(self) -> str:
        return f"http://{LOOPBACK}:{self.port}"

    @property
    def ws_url(self) -> str:
        return f"ws://{LOOPBACK}:{self.port}/v1/stream"

    @property
    def command(self) -> list[str]:
        return [
            sys.executable, "-m", "horizon.cli", "serve", "--model", str(self.model),
            "--host", LOOPBACK, "--port", str(self.port),
        ]  # fmt: skip

    def start(self) -> ServiceProcess:
        """Start the service and wait until it is ready.

        Raises:
            ServiceStartError: it exited first, or was not ready within ``ready_timeout_s``.
        """
        log_path = self.log_path
        if log_path is None:
            fd, name = tempfile.mkstemp(prefix="horizon-serve-", suffix=".log")
            os.close(fd)
            log_path = self._temporary_log = Path(name)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with log_path.open("wb") as log_file:
            self.process = subprocess.Popen(
                self.command,
                env=self.environment,
                stdout=log_file,
                stderr=subprocess.STDOUT,
                cwd=self.cwd,
            )
        deadline = time.monotonic() + self.ready_timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                code = self.process.returncode
                text = self.log_text()
                self.stop()
                raise ServiceStartError(f"the service exited with {code}:\n{text[-3000:]}")
            if self._ready():
                return self
            time.sleep(0.1)
        text = self.log_text()
        self.stop()
        raise ServiceStartError(
            f"the service was not ready within {self.ready_timeout_s:g} s:\n{text[-3000:]}"
        )

    def _ready(self) -> bool:
        try:
            with urllib.request.urlopen(self.http_url + "/readyz", timeout=1.0) as response:
                return int(response.status) == 200
        except (urllib.error.URLError, OSError):
            return False

    def get_json(self, path: str, timeout_s: float = 10.0) -> Any:
        """GET ``path`` (e.g. ``/v1/models``) and decode the JSON answer."""
        with urllib.request.urlopen(self.http_url + path, timeout=timeout_s) as response:
            return json.loads(response.read())

    def model_info(self) -> dict[str, Any]:
        """The served model's entry from ``/v1/models``."""
        models: list[dict[str, Any]] = self.get_json("/v1/models")["models"]
        return models[0]

    def metrics_text(self) -> str:
        """The Prometheus text of ``/metrics``."""
        with urllib.request.urlopen(self.http_url + "/metrics", timeout=5.0) as response:
            return str(response.read().decode())

    def log_text(self) -> str:
        path = self.log_path or self._temporary_log
        return path.read_text(errors="replace") if path is not None and path.is_file() else ""

    def stop(self, timeout_s: float = 30.0) -> None:
        """SIGTERM (streams drain, then the server exits); kill after ``timeout_s``."""
        if self.process is not None:
            if self.process.poll() is None:
                self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
            self.process = None
        if self._temporary_log is not None:
            self._temporary_log.unlink(missing_ok=True)
            self._temporary_log = None

    def __enter__(self) -> ServiceProcess:
        return self.start()

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
