"""The live page at ``/`` in a real headless Chromium: it streams a video and draws the horizon.

Debian's ``chromium`` driven by the Python ``playwright`` package (no browser download); the service
is the real one, under uvicorn on loopback, with a tiny ONNX model (no torch).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--autoplay-policy=no-user-gesture-required",
]
SMOOTHED_RGB = (0x33, 0xFF, 0x66)  # app.js SMOOTHED_COLOUR
CALIBRATED_RGB = (0xFF, 0x4D, 0xD2)  # app.js CALIBRATED_COLOUR

pytestmark = pytest.mark.browser


def _write_webm(path: Path, frames: int = 50, width: int = 320, height: int = 180) -> Path:
    """A VP8 WebM: a grey-blue scene whose sky/ground split drifts (no green anywhere)."""
    import av

    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libvpx", rate=25)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        for index in range(frames):
            image = np.zeros((height, width, 3), dtype=np.uint8)
            split = height // 2 + (index % 10) - 5
            image[:split] = (120, 130, 200)  # RGB: pale blue sky
            image[split:] = (90, 80, 80)  # dark road
            frame = av.VideoFrame.from_ndarray(image, format="rgb24")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path


@pytest.fixture(scope="module")
def playwright() -> Iterator[Any]:
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is absent (apt-get install chromium; `make browser-deps`)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as running:
        yield running


def _launch(playwright: Any, profile: Path, extra_args: tuple[str, ...] = ()) -> Any:
    """Debian's Chromium, headless, with a fresh profile (see STACK.md for the flags)."""
    return playwright.chromium.launch_persistent_context(
        str(profile),
        executable_path=str(CHROMIUM),
        headless=True,
        args=[*CHROMIUM_ARGS, *extra_args],
    )


@pytest.fixture(scope="module")
def browser_context(playwright: Any, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    context = _launch(playwright, tmp_path_factory.mktemp("chromium-profile"))
    try:
        yield context
    finally:
        context.close()


@pytest.fixture(scope="module")
def live(load_script: Callable[[str], ModuleType]) -> ModuleType:
    """tests/clients/live_service.py: the tiny model and the service process."""
    return load_script("tests/clients/live_service.py")


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write_webm(tmp_path_factory.mktemp("clip") / "clip.webm")


@pytest.fixture(scope="module")
def model(live: ModuleType, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path: Path = live.build_tiny_model(tmp_path_factory.mktemp("model") / "tiny.onnx")
    return path


class _Page:
    """A page with its console errors collected."""

    def __init__(self, context: Any, url: str) -> None:
        self.errors: list[str] = []
        self.page = context.new_page()
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda exc: self.errors.append(str(exc)))
        self.page.goto(url)

    def state(self) -> dict[str, Any]:
        value: dict[str, Any] = self.page.evaluate(
            "() => { const p = window.horizonPage; return {sent: p.sent, answered: p.answered,"
            " dropped: p.dropped, errors: p.errors, running: p.running, needsKey: p.needsKey,"
            " latest: p.latest}; }"
        )
        return value

    def pixels_of(self, rgb: tuple[int, int, int] | None = None) -> int:
        count: int = self.page.evaluate(
            """([r, g, b]) => {
                const canvas = document.getElementById("view");
                const data = canvas.getContext("2d").getImageData(0, 0, canvas.width, canvas.height).data;
                let n = 0;
                for (let i = 0; i < data.length; i += 4) {
                    if (Math.abs(data[i] - r) < 40 && Math.abs(data[i + 1] - g) < 40 && Math.abs(data[i + 2] - b) < 40) n++;
                }
                return n;
            }""",
            list(rgb or SMOOTHED_RGB),
        )
        return count

    def pixel(self, x: int, y: int) -> list[int]:
        value: list[int] = self.page.evaluate(
            """([x, y]) => Array.from(document.getElementById("view").getContext("2d")
                .getImageData(x, y, 1, 1).data)""",
            [x, y],
        )
        return value

    def close(self) -> None:
        self.page.close()


def test_page_streams_a_video_and_draws_the_horizon(
    browser_context: Any, live: ModuleType, model: Path, clip: Path
) -> None:
    with live.ServiceProcess(model) as service:
        page = _Page(browser_context, service.http_url + "/")
        try:
            assert "horizon" in page.page.title()
            page.page.set_input_files("#file", str(clip))
            page.page.wait_for_function("() => window.horizonPage.answered >= 10", timeout=60_000)
            page.page.wait_for_function("() => !window.horizonPage.running", timeout=60_000)
            state = page.state()
            assert state["sent"] >= 10 and state["errors"] == 0
            assert state["answered"] + state["dropped"] == state["sent"]
            latest = state["latest"]
            # Frames were sent at their own size (the clip is narrower than the send width).
            assert latest["image_size"] == [320, 180]
            # The thick smoothed line is on the canvas, where the last answer puts it.
            assert page.pixels_of() > 320 * 2
            width = latest["image_size"][0]
            x = width // 2
            left, right = latest["smoothed"]["left"][1], latest["smoothed"]["right"][1]
            y = left + (right - left) * x / width
            # The thin raw line is drawn over it, so look across the thick line's width.
            column = [page.pixel(x, int(y) + dy)[:3] for dy in range(-3, 4)]
            assert any(g > 200 and r < 120 and b < 160 for r, g, b in column), column
            readout = page.page.inner_text("#roll")
            assert readout.endswith("°")
            # The calibrated line (dashed) and the learnt mount's readout.
            assert latest["mount"]["frames"] >= 1 and "calibrated" in latest
            assert page.pixels_of(CALIBRATED_RGB) > 50
            mount = page.page.inner_text("#mount")
            assert mount.startswith(("calibrating:", "calibrated:")) and "±" in mount
            travel = "; travel" if latest["motion"] else "; no travel"
            assert f"({latest['mount']['frames']} frames; {latest['edges']} edges{travel})" in mount
            # The latency readout's parts add up (same frames, means of parts = mean of the whole).
            parts = page.page.evaluate("() => window.horizonPage.latencyParts")
            assert parts["frames"] >= 1
            assert parts["roundTrip"] == pytest.approx(parts["server"] + parts["transfer"])
            server_sum = parts["queued"] + parts["decode"] + parts["model"] + parts["answer"]
            assert server_sum == pytest.approx(parts["server"], rel=1e-6, abs=1e-6)
            assert 0 <= parts["server"] <= parts["roundTrip"]
            assert "= server" in page.page.inner_text("#latency")
            assert "model" in page.page.inner_text("#server-parts")
            help_text = page.page.text_content("#help") or ""  # folded: text_content, not inner
            assert "round trip" in help_text and "latency_ms" in help_text
            assert page.errors == []
        finally:
            page.close()


def test_page_asks_for_the_api_key_and_uses_it(
    browser_context: Any, live: ModuleType, model: Path, clip: Path
) -> None:
    with live.ServiceProcess(model, {"HORIZON_API_KEYS": "page-key"}) as service:
        page = _Page(browser_context, service.http_url + "/")
        try:
            page.page.set_input_files("#file", str(clip))
            page.page.wait_for_function("() => window.horizonPage.needsKey", timeout=30_000)
            assert "API key" in page.page.inner_text("#status")
            page.page.fill("#api-key", "page-key")
            page.page.press("#api-key", "Enter")
            page.page.wait_for_function("() => window.horizonPage.answered >= 5", timeout=60_000)
            assert not page.state()["needsKey"]
            assert page.errors == []
        finally:
            page.close()


def test_page_streams_the_webcam(
    playwright: Any, live: ModuleType, model: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    # Chromium's fake camera (a moving test pattern) and no permission prompt.
    fake_camera = ("--use-fake-device-for-media-stream", "--use-fake-ui-for-media-stream")
    with live.ServiceProcess(model) as service:
        context = _launch(playwright, tmp_path_factory.mktemp("chromium-camera"), fake_camera)
        try:
            page = _Page(context, service.http_url + "/")
            page.page.click("#webcam")
            page.page.wait_for_function("() => window.horizonPage.answered >= 5", timeout=60_000)
            page.page.click("#stop")
            state = page.state()
            assert state["errors"] == 0 and not state["running"]
            assert page.errors == []
        finally:
            context.close()
