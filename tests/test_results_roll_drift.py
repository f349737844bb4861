"""``docs/results/roll_drift.py``: the share of a roll each method recovers, by frame index."""

from __future__ import annotations

import math
from collections.abc import Callable
from types import ModuleType

import pytest


@pytest.fixture
def roll_drift(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("docs/results/roll_drift.py")


def _row(frame: int, true_dy: float, model_dy: float, error: float) -> dict[str, str]:
    # lines through the image centre row 100: y_left = 100 - dy/2, y_right = 100 + dy/2
    return {
        "frame": str(frame),
        "true_y_left": str(100 - true_dy / 2),
        "true_y_right": str(100 + true_dy / 2),
        "model_y_left": str(100 - model_dy / 2),
        "model_y_right": str(100 + model_dy / 2),
        "model_error": str(error),
    }


def test_the_ratio_falls_where_the_prediction_levels_off(roll_drift: ModuleType) -> None:
    width = 600.0
    tilt = width * math.tan(math.radians(9.0))  # 9 degrees: counted
    small = width * math.tan(math.radians(2.0))  # 2 degrees: not counted in the ratio
    rows = [_row(0, tilt, tilt, 0.01), _row(3, -tilt, -0.5 * tilt, 0.03), _row(2, small, 0.0, 0.5)]
    rows += [_row(40, tilt, 0.25 * tilt, 0.2)]
    bands = roll_drift.drift(rows, "model", width, min_deg=4.0)
    assert [b.name for b in bands] == ["0-3", "4-7", "8-15", "16-31", "32+"]
    first, *middle, last = bands
    assert (first.tilted, first.frames) == (2, 3)
    assert first.roll_ratio == pytest.approx((1.0 + 0.5) / 2)
    assert first.mean_le == pytest.approx((0.01 + 0.03 + 0.5) / 3)
    assert all(b.frames == 0 and b.roll_ratio is None and b.mean_le is None for b in middle)
    assert last.roll_ratio == pytest.approx(0.25) and last.mean_le == pytest.approx(0.2)
