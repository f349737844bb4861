"""``docs/results/calibration/service_check.py`` on tiny labelled sets: a content-shaped model's
streams choose their input shape per sequence as the service's do, and a fixed-shape model's rows
carry no shape."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest
import tiny_data

from service.engine import Engine

GOLDEN = Path(__file__).resolve().parent / "golden"


@pytest.fixture
def check(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("docs/results/calibration/service_check.py")


def test_content_shaped_streams_choose_their_shape(
    check: ModuleType, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(tiny_data, "WIDTH", 288)  # 3:1 frames: served at 96x32, not 96x48
    monkeypatch.setattr(tiny_data, "HEIGHT", 96)
    dataset = tiny_data.write_tiny_dataset(tmp_path / "wide", sequences=2, frames=4)
    row = check.score(dataset, Engine(GOLDEN / "tiny_content.onnx"), own_intrinsics=True)
    assert row["input_sizes"] == [(96, 32), (96, 32)]
    assert row["settle_frames"] == [None, None]
    for line in ("raw", "smoothed", "calibrated", "calibrated+edges", "calibrated+edges+motion"):
        assert 0 <= row[line]["auc"] <= 100


def test_fixed_shape_rows_have_no_shape(check: ModuleType, tmp_path: Path) -> None:
    dataset = tiny_data.write_tiny_dataset(tmp_path / "tiny", sequences=1, frames=4)
    row = check.score(dataset, Engine(GOLDEN / "tiny_temporal.onnx"), own_intrinsics=False)
    assert row["input_sizes"] == [] and len(row["settle_frames"]) == 1
