"""apply_fit moves pixels exactly as ImageFit moves lines; InputShape chooses a content-shaped
model's input."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from horizon.geometry import Horizon, ImageFit
from horizon.imaging import InputShape, InputShapeError, apply_fit


def _half_plane(width: int, height: int, line: Horizon) -> np.ndarray:
    # White above the line, black below, anti-aliased: each pixel holds the covered fraction.
    xs = np.arange(width) + 0.5
    rows = np.arange(height)[:, None].astype(np.float64)
    coverage = np.clip(line.y_at(xs)[None, :] - rows, 0.0, 1.0)
    return np.repeat(np.round(coverage * 255).astype(np.uint8)[..., None], 3, axis=2)


def _boundary_rows(image: np.ndarray, columns: list[int]) -> list[float]:
    # The sub-pixel row where the column's intensity crosses 50%, by counting the white mass.
    grey = image[..., 0].astype(np.float64) / 255.0
    return [float(grey[:, c].sum()) for c in columns]


@pytest.mark.parametrize(
    ("src", "dst", "mode"),
    [
        ((1242, 375), (448, 224), "letterbox"),
        ((1280, 720), (448, 224), "letterbox"),
        ((480, 640), (448, 224), "letterbox"),
        ((1242, 375), (625, 190), "resize"),
        ((200, 100), (448, 224), "letterbox"),
    ],
)
def test_fitted_pixels_follow_the_fitted_line(src, dst, mode) -> None:  # type: ignore[no-untyped-def]
    width, height = src
    line = Horizon(width, height, height * 0.55, height * 0.42)
    fit = ImageFit.create(mode, width, height, *dst)
    canvas = apply_fit(_half_plane(width, height, line), fit, pad_value=0)
    assert canvas.shape == (dst[1], dst[0], 3)
    expected = fit.forward(line)
    x0, _, x1, _ = fit.content_box
    columns = [int(x0 + 2), int((x0 + x1) / 2), int(x1 - 3)]
    # White mass from the canvas top = line y minus the top padding (padding is black here).
    measured = _boundary_rows(canvas, columns)
    for column, mass in zip(columns, measured, strict=True):
        y_expected = float(expected.y_at(column + 0.5)) - fit.pad_top
        assert mass == pytest.approx(y_expected, abs=0.6)


def test_wrong_size_is_refused() -> None:
    fit = ImageFit.letterbox(100, 50, 64, 32)
    with pytest.raises(ValueError, match="100x50"):
        apply_fit(np.zeros((10, 10, 3), np.uint8), fit)


# -- InputShape: the content-shaped input rule --------------------------------------------------

WIDTH_448 = InputShape("width", 448)


@pytest.mark.parametrize(
    ("frame", "shape"),
    [
        ((1242, 375), (448, 128)),  # KITTI: 135.3 rows -> 128 (no 40 % padding)
        ((1920, 1080), (448, 256)),  # 16:9: 252 -> 256
        ((1280, 720), (448, 256)),
        ((640, 480), (448, 352)),  # 4:3: 336 is a tie between 320 and 352, ties go up
        ((448, 224), (448, 224)),  # the reference shape is its own choice
        ((100, 4000), (448, 896)),  # a very tall frame is clamped to max_side
    ],
)
def test_choose_scales_to_the_target_width_and_rounds_to_the_stride(
    frame: tuple[int, int], shape: tuple[int, int]
) -> None:
    assert WIDTH_448.choose(*frame) == shape
    assert WIDTH_448.accepts(*shape)


def test_choose_by_width_and_by_area() -> None:
    assert InputShape("width", 320).choose(1242, 375) == (320, 96)
    area = InputShape("area", 448 * 224)
    assert area.choose(1242, 375) == (576, 160)
    assert area.choose(1920, 1080) == (416, 224)
    assert area.choose(448, 224) == (448, 224)
    assert InputShape("width", 8, stride=8, min_side=16).choose(640, 480) == (16, 16)


def test_content_fit_fills_the_input_and_maps_lines_exactly() -> None:
    fit = WIDTH_448.content_fit(1242, 375)
    assert (fit.dst_width, fit.dst_height) == (448, 128)
    assert fit.content_box == pytest.approx((0.0, 0.0, 448.0, 128.0))
    line = Horizon(1242, 375, 190.0, 160.0)
    there = fit.forward(line)
    assert (there.y_left, there.y_right) == pytest.approx((190.0 * 128 / 375, 160.0 * 128 / 375))
    back = fit.inverse(there)
    assert (back.y_left, back.y_right) == pytest.approx((190.0, 160.0))
    image = np.zeros((375, 1242, 3), np.uint8)
    assert apply_fit(image, fit).shape == (128, 448, 3)


def test_fit_for_frame_letterboxes_other_sizes_into_the_streams_shape() -> None:
    own = WIDTH_448.fit_for_frame(1242, 375, (448, 128))
    assert own == WIDTH_448.content_fit(1242, 375)
    other = WIDTH_448.fit_for_frame(1920, 1080, (448, 128))
    assert other == ImageFit.letterbox(1920, 1080, 448, 128)
    assert other.pad_left > 0 and other.pad_top == 0
    with pytest.raises(InputShapeError, match="not a multiple of 32"):
        WIDTH_448.fit_for_frame(1242, 375, (450, 128))


def test_state_shapes_follow_the_input() -> None:
    reference = [(128, 7, 14)] * 4
    assert WIDTH_448.state_shapes(reference, 448, 128) == [(128, 4, 14)] * 4
    assert WIDTH_448.state_shapes(reference, 320, 96) == [(128, 3, 10)] * 4
    with pytest.raises(InputShapeError):
        WIDTH_448.state_shapes(reference, 448, 32)  # below min_side


def test_metadata_round_trip() -> None:
    rule = InputShape("area", 50000, stride=16, min_side=32, max_side=640)
    entry = rule.to_dict()
    assert entry["fit"] == "resize" and "rounding" in entry
    assert InputShape.from_dict(entry) == rule
    text = json.dumps({"preset": "x", "input_shape": entry})
    assert InputShape.from_metadata_json(text) == rule
    assert InputShape.from_metadata_json(json.dumps({"preset": "x"})) is None


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mode": "height", "target": 448}, "mode"),
        ({"mode": "width", "target": 0}, "positive"),
        ({"mode": "width", "target": 448, "min_side": 48}, "multiples"),
        ({"mode": "width", "target": 448, "min_side": 896, "max_side": 64}, "min_side <= max_side"),
    ],
)
def test_invalid_rules_are_rejected(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(InputShapeError, match=message):
        InputShape(**kwargs)


def test_malformed_metadata_entries_are_rejected() -> None:
    with pytest.raises(InputShapeError, match="malformed"):
        InputShape.from_dict({"mode": "width"})
    with pytest.raises(InputShapeError, match="JSON object"):
        InputShape.from_metadata_json(json.dumps({"input_shape": [448]}))
    with pytest.raises(InputShapeError, match="not JSON"):
        InputShape.from_metadata_json("{")
    with pytest.raises(InputShapeError, match="positive"):
        WIDTH_448.choose(0, 10)


def test_a_recorded_content_shape_option_reads_as_a_rule() -> None:
    assert InputShape.from_option(["area", "30720"]) == InputShape("area", 30720)
    assert InputShape.from_option(None) is None and InputShape.from_option([]) is None
    for bad in (["height", "9"], ["area", "lots"], ["width"]):
        with pytest.raises(InputShapeError):
            InputShape.from_option(bad)
