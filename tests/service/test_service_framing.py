"""The cheap per-frame path: reduced-scale decoding and the single resample keep the geometry exact.

The line model measures the drawn line in its input canvas, so a frame decoded at 1/k whose
reduction were not exactly accounted for in the fit would come back shifted by up to ``k`` pixels.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from service_models import encode, random_frames, sky_ground_image

from horizon.geometry import Horizon, ImageFit
from horizon.imaging import apply_fit
from service.engine import Engine
from service.framing import box_reduce, fit_pixels, reduction_for
from service.images import BadImage, ImageHeader, check_limits, decode_bgr
from service.stream import StreamState

_ENGINES: dict[Path, Engine] = {}


def _engine(path: Path) -> Engine:
    if path not in _ENGINES:
        _ENGINES[path] = Engine(path)
    return _ENGINES[path]


@pytest.mark.parametrize(
    ("size", "expected"),
    [((448, 224), 1), ((700, 300), 1), ((1242, 375), 2), ((1920, 1080), 4), ((4000, 3000), 8)],
)
def test_reduction_is_the_largest_that_upsamples_nothing(
    size: tuple[int, int], expected: int
) -> None:
    fit = ImageFit.letterbox(*size, 448, 224)
    assert reduction_for(fit) == expected
    assert expected * max(fit.scale_x, fit.scale_y) <= 1.0


def test_box_reduce_averages_blocks_and_replicates_the_edge() -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (10, 13, 3), dtype=np.uint8)
    reduced = box_reduce(image, 2)
    assert reduced.shape == (5, 7, 3)
    padded = np.pad(image.astype(np.float64), ((0, 0), (0, 1), (0, 0)), mode="edge")
    blocks = padded.reshape(5, 2, 7, 2, 3).mean(axis=(1, 3))
    assert np.abs(reduced - blocks).max() <= 0.5 + 1e-9


@pytest.mark.parametrize("k", [2, 4, 8])
def test_a_jpeg_decoded_at_1_over_k_is_the_box_filtered_full_decode(k: int) -> None:
    """Same corner coordinates x / k: no shift of even a quarter pixel between the two."""
    (rgb,) = random_frames(1, 1242, 375, seed=3)
    data = encode(rgb, ".jpg", quality=95)
    header = check_limits(data, 1 << 24, 1 << 26)
    reduced = decode_bgr(data, header, reduction=k).astype(np.float64)
    boxed = box_reduce(decode_bgr(data, header), k).astype(np.float64)
    assert reduced.shape == boxed.shape == (-(-375 // k), -(-1242 // k), 3)
    inner = (slice(2, -2), slice(2, -2))
    error = np.abs(reduced - boxed)[inner].mean()
    for shift in (-0.25, 0.25):
        moved = cv2.warpAffine(
            boxed, np.float32([[1, 0, shift], [0, 1, shift]]), boxed.shape[1::-1]
        )
        assert error < np.abs(reduced - moved)[inner].mean()
    assert error < 3.0


def test_a_decoded_size_that_disagrees_with_the_header_is_refused() -> None:
    (rgb,) = random_frames(1, 64, 48, seed=4)
    data = encode(rgb, ".jpg")
    with pytest.raises(BadImage, match="at 1/2"):
        decode_bgr(data, ImageHeader("jpeg", 128, 96), reduction=2)


def test_the_single_resample_is_close_to_the_training_fit() -> None:
    (rgb,) = random_frames(1, 1242, 375, seed=5)
    fit = ImageFit.letterbox(1242, 375, 448, 224)
    ours = fit_pixels(rgb, fit, 127).astype(np.float64)
    training = apply_fit(rgb, fit, 127).astype(np.float64)
    rows = slice(int(fit.pad_top) + 2, int(fit.pad_top + 375 * fit.scale_y) - 2)
    assert np.abs(ours - training)[rows].mean() < 2.0
    assert (ours[: int(fit.pad_top)] == 127).all()  # the padding stays padding


def _measured_line(engine: Engine, data: bytes, reduce: bool) -> tuple[Horizon, float, int]:
    header = check_limits(data, 1 << 26, 1 << 26)
    prepared = engine.prepare_encoded(data, header, reduce)
    (result,) = engine.run([prepared.image], [()])
    estimate = StreamState("p", "", (), smoothing=1.0).observe(0, prepared.fit, result)
    return estimate.raw, min(prepared.fit.scale_x, prepared.fit.scale_y), prepared.reduction


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    width=st.integers(1100, 4000),
    height=st.integers(300, 2000),
    left=st.floats(0.25, 0.75),
    right=st.floats(0.25, 0.75),
)
def test_reduced_jpeg_frames_give_the_drawn_line_back(
    toy_models: dict[str, Path], width: int, height: int, left: float, right: float
) -> None:
    """Decoded at 1/k, a JPEG's line matches the full decode's to a fraction of a canvas pixel."""
    engine = _engine(toy_models["line"])
    truth = Horizon(width, height, left * height, right * height)
    data = encode(sky_ground_image(truth, samples=4), ".jpg", quality=95)
    reduced, scale, k = _measured_line(engine, data, reduce=True)
    full, _, _ = _measured_line(engine, data, reduce=False)
    assert k >= 2
    canvas_px = 1.0 / scale  # sent pixels per canvas pixel
    for got, want in ((reduced.y_left, full.y_left), (reduced.y_right, full.y_right)):
        assert got == pytest.approx(want, abs=0.25 * canvas_px)
    # Both near the drawn line (JPEG's chroma subsampling blurs the red/green edge a little).
    assert reduced.y_left == pytest.approx(truth.y_left, abs=canvas_px)
    assert reduced.y_right == pytest.approx(truth.y_right, abs=canvas_px)
