"""docs/results/folds/curve.py on a hand-made epochs.csv: fold score per epoch, CPU-hours."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest


@pytest.fixture(scope="module")
def curve(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("docs/results/folds/curve.py")


def _epochs(run: Path, rows: list[tuple[int, int, float, dict[str, float]]]) -> None:
    run.mkdir(parents=True)
    with (run / "epochs.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["epoch", "global_step", "train_loss", "val_auc_by_set", "elapsed_s"])
        for epoch, step, elapsed, by_set in rows:
            writer.writerow([epoch, step, 0.01, json.dumps(by_set), elapsed])


def test_the_fold_score_is_the_worst_set_of_each_epoch(curve: ModuleType, tmp_path: Path) -> None:
    run = tmp_path / "fa_r9"
    _epochs(
        run,
        [
            (1, 120, 1800.0, {"data/a/val_video": 0.50, "data/a/val_video_remount": 0.25}),
            (2, 240, 3600.0, {"data/a/val_video": 0.40, "data/a/val_video_remount": 0.60}),
        ],
    )
    points = curve.read_curve(run, threads=2)
    assert [p.step for p in points] == [120, 240]
    assert [p.fold_score for p in points] == pytest.approx([25.0, 40.0])
    assert [p.cpu_hours for p in points] == pytest.approx([1.0, 2.0])  # elapsed h x 2 threads
    assert points[1].by_set == pytest.approx({"val_video": 40.0, "val_video_remount": 60.0})
    text = curve.table(run, points)
    assert "| 2 | 240 | 2.00 | 40.00 | 60.00 | 40.00 |" in text


def test_an_epoch_without_per_set_auc_is_refused(curve: ModuleType, tmp_path: Path) -> None:
    run = tmp_path / "fb_r9"
    _epochs(run, [(1, 120, 60.0, {})])
    with pytest.raises(ValueError, match="epoch 1 has no per-set validation AUC"):
        curve.read_curve(run)
