"""``horizon image`` against the real service's REST endpoint."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import pytest
from conftest import FRAME_HEIGHT, FRAME_WIDTH, synthetic_frame
from live_service import ServiceProcess

from clients.image import ImageRequestError, main, request_horizon


def test_image_prints_the_answer_and_draws_it(
    service: ServiceProcess, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    image = tmp_path / "frame.jpg"
    cv2.imwrite(str(image), synthetic_frame(3))
    drawn = tmp_path / "drawn.png"
    assert main([str(image), "--url", service.http_url, "--draw", str(drawn)]) == 0
    answer = json.loads(capsys.readouterr().out)
    assert answer["image_size"] == [FRAME_WIDTH, FRAME_HEIGHT]
    assert {"horizon", "pose", "latency_ms"} <= set(answer)
    picture = cv2.imread(str(drawn))
    assert picture is not None and picture.shape == (FRAME_HEIGHT, FRAME_WIDTH, 3)
    assert (picture != synthetic_frame(3)).any()


def test_intrinsics_change_the_pose_not_the_line(service: ServiceProcess, tmp_path: Path) -> None:
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), synthetic_frame(1))
    default = request_horizon(image, service.http_url)
    given = request_horizon(image, service.http_url, intrinsics=(300.0, 300.0, 80.0, 20.0))
    assert given["horizon"]["left"] == pytest.approx(default["horizon"]["left"])
    assert given["pose"]["pitch_deg"] != pytest.approx(default["pose"]["pitch_deg"], abs=1e-3)


def test_refused_image_names_the_service_error(
    service: ServiceProcess, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bogus = tmp_path / "not_an_image.png"
    bogus.write_bytes(b"certainly not a PNG")
    assert main([str(bogus), "--url", service.http_url]) == 1
    err = capsys.readouterr().err
    # The service's status and error code reach the user (415 unsupported_media_type here).
    assert re.search(r"HTTP 4\d\d: [a-z_]+: ", err), err
    with pytest.raises(ImageRequestError, match=r"HTTP 4\d\d"):
        request_horizon(bogus, service.http_url)


def test_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path / "absent.jpg")]) == 1
    assert "absent.jpg" in capsys.readouterr().err


def test_a_busy_service_is_retried_after_the_time_it_asks_for(tmp_path: Path) -> None:
    import http.server
    import itertools
    import threading
    import time

    answered: list[float] = []

    class Busy(http.server.BaseHTTPRequestHandler):
        def do_POST(self) -> None:
            self.rfile.read(int(self.headers["Content-Length"]))
            answered.append(time.monotonic())
            busy = len(answered) <= 2
            body = (
                b'{"error": {"code": "overloaded", "message": "busy"}}'
                if busy
                else b'{"image_size": [4, 4], "horizon": {}, "pose": null, "latency_ms": 1}'
            )
            self.send_response(503 if busy else 200)
            if busy:
                self.send_header("Retry-After", "0.2")
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Busy)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{server.server_address[1]}"
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), synthetic_frame(2))
    try:
        assert request_horizon(image, url)["image_size"] == [4, 4]
        assert len(answered) == 3
        assert min(b - a for a, b in itertools.pairwise(answered)) >= 0.19
        answered.clear()
        with pytest.raises(ImageRequestError, match="HTTP 503: overloaded"):
            request_horizon(image, url, retries=1)
        assert len(answered) == 2
    finally:
        server.shutdown()
        server.server_close()
