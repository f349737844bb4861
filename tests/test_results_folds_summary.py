"""docs/results/folds/folds_summary.py on hand-made evaluate outputs: fold and recipe scores."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

SCRIPT = "docs/results/folds/folds_summary.py"


@pytest.fixture(scope="module")
def summary(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script(SCRIPT)


def _write(root: Path, fold: str, aucs: dict[str, list[float]]) -> None:
    """One fold: ``aucs[method]`` = AUC (0-1) on the four sets, in SETS order."""
    sets = ("val_video", "val_video_remount", "val_stills", "val_stills_remount")
    for index, name in enumerate(sets):
        folder = root / fold / name
        folder.mkdir(parents=True)
        methods = {
            key: {"auc_horizon": values[index], "bias_left": 0.002, "bias_right": -0.001}
            for key, values in aucs.items()
        }
        methods["model_smoothed"] = {"auc_horizon": 0.99}  # ignored: not a fold row
        labels = {"model": "r1"}
        (folder / "metrics.json").write_text(json.dumps({"methods": methods, "labels": labels}))


def test_scores_are_the_worst_set_then_the_worse_fold(summary: ModuleType, tmp_path: Path) -> None:
    _write(
        tmp_path,
        "a",
        {
            "model": [0.80, 0.70, 0.75, 0.72],
            "compare:r2": [0.78, 0.74, 0.76, 0.73],
            "mount_prior": [0.60, 0.10, 0.65, 0.12],
            "compare:default": [0.79, 0.69, 0.70, 0.71],
        },
    )
    _write(
        tmp_path,
        "b",
        {
            "model": [0.85, 0.80, 0.82, 0.81],
            "compare:r2": [0.70, 0.60, 0.72, 0.66],
            "mount_prior": [0.90, 0.15, 0.80, 0.14],
            "compare:default": [0.81, 0.75, 0.77, 0.70],
        },
    )
    folds = {f: summary.read_fold(tmp_path / f) for f in ("a", "b")}
    assert summary.recipes(folds) == ["r1", "r2"]
    assert summary.fold_score(folds["a"], "r1") == pytest.approx(70.0)
    assert summary.fold_score(folds["b"], "r2") == pytest.approx(60.0)
    assert summary.recipe_score(folds, "r1") == pytest.approx(70.0)  # fold a is its worse
    assert summary.recipe_score(folds, "r2") == pytest.approx(60.0)  # fold b is its worse
    text = summary.render(folds)
    assert "- best: **r1**" in text
    assert "(+2 / -1)" in text  # the bias in units of 10^-3 of the height
    lines = summary.must_show(folds, "r1")
    assert "- fold a, val_video: 80.00, beats every reference" in lines
    assert "- fold b, val_video: 85.00, does not beat mount prior" in lines
    assert any(
        "fold a, video: re-mounted 70.00 vs as recorded 80.00 (not within" in x for x in lines
    )
    assert any("fold b, stills: re-mounted 81.00 vs as recorded 82.00 (within" in x for x in lines)


def test_a_missing_set_is_a_clear_error(summary: ModuleType, tmp_path: Path) -> None:
    (tmp_path / "a" / "val_video").mkdir(parents=True)
    with pytest.raises(SystemExit, match=r"evaluate_folds\.sh"):
        summary.read_fold(tmp_path / "a")
