"""The exact inverse mapping: a model that *measures* the drawn line gives it back in sent pixels.

The line model (service_models.line_model) reads a synthetic sky/ground image in its input canvas,
so the answer is right only if the fit into the model input and the map back both are.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from service_harness import assert_line
from service_models import encode, sky_ground_image

from horizon.geometry import Horizon
from service.engine import Engine
from service.stream import StreamState

ClientFactory = Callable[..., TestClient]

SIZES = [(1242, 375), (1280, 720), (640, 480), (480, 640)]


def _lines(width: int, height: int) -> list[Horizon]:
    return [
        Horizon(width, height, 0.45 * height, 0.6 * height),  # falls to the right
        Horizon(width, height, 0.7 * height, 0.3 * height),  # rises
        Horizon(width, height, 0.5 * height, 0.5 * height),  # level
    ]


@pytest.mark.parametrize("model", ["line", "line_resize"])
@pytest.mark.parametrize(("width", "height"), SIZES)
def test_known_horizon_comes_back_in_sent_pixels(
    client_factory: ClientFactory, model: str, width: int, height: int
) -> None:
    client = client_factory(model=model)
    for truth in _lines(width, height):
        response = client.post(
            "/v1/horizon",
            content=encode(sky_ground_image(truth)),
            headers={"Content-Type": "image/png"},
        )
        assert response.status_code == 200, response.text
        # Resampling the image into the canvas costs well under 0.1 px here.
        assert_line(response.json()["horizon"], truth, tol=0.002 * height)


def test_known_horizon_over_the_websocket(client_factory: ClientFactory) -> None:
    client = client_factory(model="line")
    with client.websocket_connect("/v1/stream") as ws:
        ws.send_text(json.dumps({"type": "start", "smoothing": 1.0}))
        assert ws.receive_json()["type"] == "started"
        for width, height in SIZES:
            truth = _lines(width, height)[1]
            ws.send_bytes(encode(sky_ground_image(truth)))
            message = ws.receive_json()
            assert message["image_size"] == [width, height]
            assert_line(message["horizon"], truth, tol=0.002 * height)
            assert message["horizon"]["offset_px"] == pytest.approx(
                truth.omega - height / 2, abs=0.002 * height
            )
            # a level camera with the default (centred) intrinsics and a rising line has roll > 0
            assert message["pose"]["roll_deg"] > 0


@settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    width=st.integers(120, 2000),
    height=st.integers(120, 2000),
    left=st.floats(0.2, 0.8),
    right=st.floats(0.2, 0.8),
)
@example(width=1005, height=120, left=0.75, right=0.75)  # 0.21 canvas px off (found by CI's run)
def test_inverse_mapping_property(
    toy_models: dict[str, Path], width: int, height: int, left: float, right: float
) -> None:
    engine = _line_engine(toy_models["line"])
    truth = Horizon(width, height, left * height, right * height)
    prepared = engine.prepare(sky_ground_image(truth, samples=4))
    (result,) = engine.run([prepared.image], [()])
    stream = StreamState("p", "", (), smoothing=1.0)
    estimate = stream.observe(0, prepared.fit, result)
    # A canvas pixel is 1/scale sent pixels. The bilinear warp of a hard sky/ground edge moves the
    # coverage the toy model reads by up to about a fifth of one (0.21 at 1005x120, the same before
    # and after the reduced-decode path): allow 0.3.
    tol = 0.3 / min(prepared.fit.scale_x, prepared.fit.scale_y)
    assert estimate.raw.y_left == pytest.approx(truth.y_left, abs=tol)
    assert estimate.raw.y_right == pytest.approx(truth.y_right, abs=tol)


_ENGINES: dict[Path, Engine] = {}


def _line_engine(path: Path) -> Engine:
    if path not in _ENGINES:
        _ENGINES[path] = Engine(path)
    return _ENGINES[path]
