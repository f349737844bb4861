"""``make demo`` (:mod:`clients.demo`) end to end on a tiny model, a short synthetic clip and the first
frames of the committed dashcam clip (the full demo is ``make demo``)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import cv2
import pytest
from live_service import build_tiny_model

from clients.demo import DASHCAM_ASSET, DemoError, main, resolve_model, training_mean
from horizon.cli import VERBS

DASHCAM_FRAMES = 12


@pytest.fixture(scope="module")
def demo_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_tiny_model(
        tmp_path_factory.mktemp("model") / "tiny.onnx",
        training={"train_mean": {"offset": 0.05, "slope": 0.0, "n_labels": 9}},
    )


def test_demo_writes_every_part(
    demo_model: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, docs = tmp_path / "demo_out", tmp_path / "docs"
    argv = ["--model", str(demo_model), "--out", str(out), "--cache", str(tmp_path / "cache")]
    argv += ["--seconds", "0.4", "--no-real", "--threads", "1", "--docs", str(docs)]
    argv += ["--dashcam-frames", str(DASHCAM_FRAMES)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    # The summary says which parts ran and what the numbers mean.
    assert "synthetic   ran" in printed and "dashcam     ran" in printed
    assert "kitti_0005  skipped: --no-real" in printed
    assert "training mean" in printed and "mount prior" in printed
    assert "A_TV of the estimate (no labels)" in printed and "What the numbers mean" in printed
    metrics = json.loads((out / "metrics.json").read_text())
    for part in ("synthetic", "dashcam"):
        for name in ("annotated.mp4", "results.jsonl", "trajectory.png"):
            assert (out / part / name).stat().st_size > 0, (part, name)
    synthetic = metrics["synthetic"]
    assert synthetic["clip"]["fps"] == 25.0
    assert synthetic["stream"]["answered"] == 10 and synthetic["stream"]["dropped"] == 0
    assert set(synthetic["baselines"]) == {"training_mean", "mount_prior"}
    for scores in (synthetic["model_metrics"]["smoothed"], synthetic["baselines"]["mount_prior"]):
        assert 0.0 <= scores["auc"] <= 1.0 and scores["a_tv"] >= 0.0
    assert synthetic["steadiness"]["truth"]["a_tv"] >= 0.0
    assert metrics["model"]["training_mean"] == {"offset": 0.05, "slope": 0.0}
    assert "kitti_0005" not in metrics and metrics["parts"]["kitti_0005"] == "skipped: --no-real"

    dashcam = metrics["dashcam"]
    assert dashcam["source"] == str(DASHCAM_ASSET)
    assert dashcam["stream"]["answered"] == DASHCAM_FRAMES
    assert "model_metrics" not in dashcam and "60 degrees" in dashcam["intrinsics"]
    assert dashcam["steadiness"]["smoothed"]["a_tv"] >= 0.0
    # The clip's lane lines are clear: the vanishing point is found in every streamed frame, near
    # the middle of the frame (whatever the model says).
    lanes = dashcam["lanes"]
    assert lanes["frames_with_point"] == DASHCAM_FRAMES
    assert 0.0 <= lanes["smoothed"]["median_abs"] <= lanes["smoothed"]["p90_abs"]
    frame = cv2.imread(str(docs / "demo_frame.png"))
    assert frame is not None and frame.shape == (360, 640, 3)
    assert (docs / "demo_trajectory.png").is_file()
    # A second run reuses the rendered clip.
    assert main([*argv, "--no-dashcam"]) == 0
    printed = capsys.readouterr().out
    assert "reusing the rendered clip" in printed and "dashcam     skipped: --no-dashcam" in printed


def test_the_committed_clip_is_there() -> None:
    assert DASHCAM_ASSET.stat().st_size == 2_641_803
    assert (DASHCAM_ASSET.parent / "LICENSE").read_text().startswith("solidWhiteRight.mp4")


def test_horizon_demo_verb_runs_the_clients_demo() -> None:
    assert VERBS["demo"][0] == "clients.demo"


def test_model_resolution(tmp_path: Path) -> None:
    with pytest.raises(DemoError, match="no model to serve"):
        resolve_model(None, tmp_path)
    with pytest.raises(DemoError, match="no such file"):
        resolve_model(tmp_path / "absent.onnx", tmp_path)
    older, newer = tmp_path / "a.onnx", tmp_path / "b.onnx"
    older.write_bytes(b"x")
    newer.write_bytes(b"x")
    now = time.time()
    os.utime(older, (now - 100, now - 100))
    assert resolve_model(None, tmp_path) == newer
    (tmp_path / "default.onnx").write_bytes(b"x")
    os.utime(tmp_path / "default.onnx", (now - 500, now - 500))
    assert resolve_model(None, tmp_path) == tmp_path / "default.onnx"


def test_missing_model_is_a_clear_exit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--model", str(tmp_path / "none.onnx"), "--out", str(tmp_path / "o")]) == 2
    assert "none.onnx: no such file" in capsys.readouterr().err


def test_training_mean_from_metadata() -> None:
    assert training_mean({"train_mean": {"offset": 0.1, "slope": -0.02, "n_labels": 3}}) == (
        0.1,
        -0.02,
    )
    assert training_mean({"mean_offset": 0.2, "mean_slope": 0.0}) == (0.2, 0.0)
    assert training_mean({"epochs": 3}) is None
