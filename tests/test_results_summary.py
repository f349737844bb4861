"""``docs/results/summary.py``: the results tables follow the rows the evaluations wrote."""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType

import pytest


@pytest.fixture
def summary(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("docs/results/summary.py")


def _doc(aucs: dict[str, float]) -> dict[str, object]:
    methods = {
        k: {"auc_horizon": v, "atv": 0.001, "mse": 0.002, "auc_pose": 0.5} for k, v in aucs.items()
    }
    return {"methods": methods, "labels": {k: k for k in aucs}}


def test_compared_rows_come_from_the_metrics_in_their_order(summary: ModuleType) -> None:
    docs = {
        "kitti0013": _doc(
            {
                "model": 0.7,
                "compare:stage-1 default": 0.6,
                "compare:stage-6 default": 0.8,
                "mount_prior": 0.9,
            }
        ),
        "kitti0005": _doc(
            {"model": 0.5, "compare:stage-6 twin": 0.4, "compare:stage-1 default": 0.3}
        ),
    }
    keys = [k for k, _ in summary.columns(docs)]
    compared = [k for k in keys if k.startswith("compare:")]
    assert compared == [
        "compare:stage-1 default",
        "compare:stage-6 default",
        "compare:stage-6 twin",
    ]
    assert keys.index("single") < keys.index(compared[0]) and keys.index(compared[-1]) < keys.index(
        "mount_prior"
    )
    header, _, row_13, row_05 = summary.compact_table(docs)
    assert header.split(" | ")[1:4] == ["default (served)", "+ smoothing", "twin (served)"]
    assert "stage-6 twin" in header and "twin + smoothing" not in header
    cells_13 = row_13.strip("| ").split(" | ")
    # the best of the row in bold, a method the set was not evaluated with as a dash
    assert cells_13[0] == "KITTI 0013 as recorded (validation)"
    assert cells_13[1:4] == ["70.0", "–", "–"]
    assert "**90.0**" in cells_13
    assert row_05.strip("| ").split(" | ")[1] == "**50.0**"
