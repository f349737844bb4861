"""Real KITTI frames streamed through the websocket score what `horizon evaluate` scores.

Builds drive 0005 in the paper's format (625x190) from ../shared/data, evaluates the shipped ONNX
model with `horizon evaluate`, streams the same PNG files through a real uvicorn, and compares the
metrics computed from the service's raw answers, and its calibrated answers (edges and motion
on, the default) with evaluate's calibrated row with edges and motion. Skips without the real data, the shipped model or
torch (the serve-only runtime).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from service_harness import running_server, stream_files

from horizon.data.labels import read_labels
from horizon.geometry import Horizon, max_horizon_error
from horizon.metrics import average_total_variation, horizon_auc, mse
from service.app import create_app
from service.settings import Settings

DEFAULT_MODEL = Path(__file__).resolve().parents[2] / "models" / "default.onnx"

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason=f"{DEFAULT_MODEL} is absent"),
]


def test_streamed_kitti_metrics_equal_horizon_evaluate(kitti_raw: Path, tmp_path: Path) -> None:
    # `horizon evaluate` needs the training stack; the serve-only runtime test has none.
    pytest.importorskip("torch")
    from horizon.data.cli import main as data_main
    from horizon.evaluation import main as evaluate_main

    out = tmp_path / "kitti"
    assert data_main(["kitti", "--raw", str(kitti_raw), "--out", str(out), "--split", "all"]) == 0
    drive = out / "2011_09_26_drive_0005"
    labels = read_labels(drive)
    assert (
        evaluate_main(
            ["--model", str(DEFAULT_MODEL), "--data", str(drive), "--out", str(tmp_path / "e")]
        )
        == 0
    )
    methods = json.loads((tmp_path / "e" / "metrics.json").read_text())["methods"]
    expected, calibrated = methods["model"], methods["model_calibrated_motion"]

    settings = Settings(model=DEFAULT_MODEL)
    with running_server(create_app(settings), settings) as (base, _):
        answers = stream_files(
            base.replace("http", "ws") + "/v1/stream",
            [drive / label.image for label in labels],
            start={"smoothing": 1.0},
        )
    assert [a["type"] for a in answers] == ["horizon"] * len(labels)
    errors = [
        max_horizon_error(
            Horizon(label.width, label.height, a["horizon"]["left"][1], a["horizon"]["right"][1]),
            label.horizon,
        )
        for a, label in zip(answers, labels, strict=True)
    ]
    assert horizon_auc(errors) == pytest.approx(expected["auc_horizon"], abs=1e-5)
    assert mse(errors) == pytest.approx(expected["mse"], rel=1e-4)
    assert average_total_variation([errors]) == pytest.approx(expected["atv"], rel=1e-3, abs=1e-7)
    assert all(a["edges"] >= 0 for a in answers)
    assert [a["motion"] for a in answers][:1] == [False]  # the first frame has no previous one
    assert sum(a["motion"] for a in answers) > len(answers) // 2
    errors = [
        max_horizon_error(
            Horizon(
                label.width, label.height, a["calibrated"]["left"][1], a["calibrated"]["right"][1]
            ),
            label.horizon,
        )
        for a, label in zip(answers, labels, strict=True)
    ]
    assert horizon_auc(errors) == pytest.approx(calibrated["auc_horizon"], abs=1e-5)
    assert mse(errors) == pytest.approx(calibrated["mse"], rel=1e-4)
