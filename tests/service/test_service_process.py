"""``service.process``: the real ``horizon serve`` as a child process, ready when it says so."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from service.process import LOOPBACK, ServiceProcess, ServiceStartError


def test_a_started_service_answers_then_stops_and_frees_its_port(
    toy_models: dict[str, Path], tmp_path: Path
) -> None:
    log = tmp_path / "serve.log"
    with ServiceProcess(toy_models["temporal"], log_path=log, threads=1) as service:
        assert service.model_info()["preset"]
        assert "horizon" in service.metrics_text()
        process = service.process
        assert process is not None and process.poll() is None
    assert process.returncode is not None and service.process is None
    with pytest.raises(ConnectionRefusedError):  # nothing listens there any more
        socket.create_connection((LOOPBACK, service.port), timeout=2).close()
    assert log.is_file()


def test_a_service_that_cannot_start_raises_with_its_log(tmp_path: Path) -> None:
    service = ServiceProcess(tmp_path / "missing.onnx", ready_timeout_s=60)
    with pytest.raises(ServiceStartError, match="exited with") as caught:
        service.start()
    assert "missing.onnx" in str(caught.value)
    assert service.process is None
