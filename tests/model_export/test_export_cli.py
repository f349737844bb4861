"""``horizon export``: one command writes the model, checks parity, makes the int8 copy and the
Triton repository, and records what it measured."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from horizon.cli import main as horizon_main
from model_export import cli
from model_export.golden import tiny_model
from model_export.onnx_export import read_metadata


@pytest.fixture()
def tiny_checkpoint(monkeypatch: pytest.MonkeyPatch) -> None:
    """Stand the tiny golden network in for a checkpoint (real checkpoints are tested as slow)."""

    def load(args: Any) -> tuple[Any, dict[str, Any]]:
        extra = {
            "epoch": 3,
            "best_auc": 0.9,
            "optimizer": {"huge": 1},
            "history": [{"e": 1}, {"e": 2}],
        }
        return tiny_model(), cli.training_summary(extra, {"name": "tiny_temporal"})

    monkeypatch.setattr(cli, "_load_model", load)


def test_export_verify_int8_triton(
    tiny_checkpoint: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    metrics = tmp_path / "metrics.json"
    metrics.write_text(
        json.dumps({"data": "kitti", "methods": {"model": {"auc_horizon": 0.8}, "vp": {}}})
    )
    out = tmp_path / "models" / "tiny.onnx"
    status = horizon_main(
        [
            "export", "--checkpoint", "unused.pt", "--out", str(out), "--verify",
            "--int8", "--calibration", "synth:12", "--eval-frames", "synth:8", "--keep-int8",
            "--triton-repo", str(tmp_path / "triton"), "--metrics-json", str(metrics),
        ]
    )  # fmt: skip
    printed = capsys.readouterr().out
    assert status == 0, printed
    assert "parity PASS: 64 steps" in printed
    for name in ("backbone+minmax", "backbone+percentile", "all+minmax", "all+percentile"):
        assert f"int8 ({name})" in printed
    assert "on 8 frames" in printed
    meta = read_metadata(out)
    assert meta.training["epoch"] == 3 and "optimizer" not in meta.training
    assert meta.training["last_epoch"] == {"e": 2}
    assert meta.training["exporter"]["opset"] == 18
    assert meta.metrics["evaluations"][0]["model"] == {"auc_horizon": 0.8}
    assert "vp" not in meta.metrics["evaluations"][0]
    int8 = read_metadata(tmp_path / "models" / "tiny_int8.onnx")
    assert int8.precision == "int8" and "int8_vs_fp32" in int8.metrics
    assert (tmp_path / "triton" / "horizon" / "config.pbtxt").is_file()
    report = json.loads((tmp_path / "models" / "tiny.export.json").read_text())
    assert report["parity"]["passed"] and report["parity"]["steps"] == 64
    int8_report = report["int8"]
    assert set(int8_report["candidates"]) == {
        "backbone+minmax", "backbone+percentile", "all+minmax", "all+percentile"
    }  # fmt: skip
    assert int8_report["chosen"] in int8_report["candidates"]
    for candidate in int8_report["candidates"].values():
        assert set(candidate["speed"]) == {"batch1", "batch8"}
    # Only the chosen candidate stays, under the plain name.
    assert sorted(p.name for p in (tmp_path / "models").glob("*.onnx")) == [
        "tiny.onnx",
        "tiny_int8.onnx",
    ]
    chosen = int8_report["candidates"][int8_report["chosen"]]
    scope, method = int8_report["chosen"].split("+")
    assert int8.training["quantization"]["scope"] == scope
    assert int8.training["quantization"]["calibration"].startswith(method[:3])
    assert int8.metrics["int8_vs_fp32"]["speed"] == chosen["speed"]


def test_int8_without_labels_is_not_shipped(
    tiny_checkpoint: None,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from model_export import frames

    # Frames without truth: the AUC change cannot be measured, so the file must not stay.
    real = frames.parse_frame_spec

    def unlabelled(*args: Any, **kwargs: Any) -> frames.FrameSet:
        found = real(*args, **kwargs)
        found.horizons = [None] * len(found)
        return found

    monkeypatch.setattr(cli, "parse_frame_spec", unlabelled)
    out = tmp_path / "tiny.onnx"
    status = cli.main(
        ["--checkpoint", "x.pt", "--out", str(out), "--int8", "--int8-scope", "backbone",
         "--calibration", "synth:6"]
    )  # fmt: skip
    assert status == 0
    assert "does NOT qualify" in capsys.readouterr().out
    assert not (tmp_path / "tiny_int8.onnx").exists()


def test_each_fp32_first_count_is_a_candidate(
    tiny_checkpoint: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "tiny.onnx"
    status = cli.main(
        ["--checkpoint", "x.pt", "--out", str(out), "--int8", "--int8-scope", "all",
         "--int8-calibration", "minmax", "--int8-fp32-first", "0", "2", "--calibration", "synth:6",
         "--eval-frames", "synth:4", "--keep-int8"]
    )  # fmt: skip
    assert status == 0
    candidates = json.loads((tmp_path / "tiny.export.json").read_text())["int8"]["candidates"]
    assert set(candidates) == {"all+minmax", "all+minmax+fp32first2"}
    assert candidates["all+minmax+fp32first2"]["quantization"]["fp32_first_convs"] == 2
    assert candidates["all+minmax"]["quantization"]["fp32_first_convs"] == 0
    assert "int8 (all+minmax+fp32first2)" in capsys.readouterr().out


def test_errors_are_reported_not_raised(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status = cli.main(
        ["--checkpoint", str(tmp_path / "missing.pt"), "--out", str(tmp_path / "m.onnx")]
    )
    assert status == 2
    assert "missing.pt" in capsys.readouterr().err


def test_training_summary_keeps_the_train_mean() -> None:
    summary = cli.training_summary({"train_mean": {"offset": 0.1}, "rng": [1, 2]}, {"name": "x"})
    assert summary == {"config": {"name": "x"}, "train_mean": {"offset": 0.1}}


def test_a_failed_int8_names_the_closest_candidate_not_the_fastest() -> None:
    from model_export.quantize import PrecisionComparison

    def compared(auc_int8: float | None, mean_le: float) -> PrecisionComparison:
        fp32 = None if auc_int8 is None else 71.43
        return PrecisionComparison(789, mean_le, 0.05, fp32, auc_int8, ("val",))

    reason = cli.failure_reason(
        {"all+minmax": compared(69.21, 0.0178), "backbone+percentile": compared(70.83, 0.0086)}
    )
    assert reason.startswith("closest of 2: backbone+percentile, AUC -0.60 points, mean L_e vs")
    assert "0.0086" in reason and "limits 0.5 and 0.005" in reason
    assert cli.failure_reason({"backbone+minmax": compared(None, 0.001)}) == (
        "no labelled frames to measure AUC on"
    )


def test_content_shaped_export_verifies_every_shape(
    tiny_checkpoint: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "content.onnx"
    status = cli.main(
        ["--checkpoint", "x.pt", "--out", str(out), "--content-shaped", "--shape-stride", "8",
         "--shape-min", "16", "--shape-max", "192", "--verify", "--verify-steps", "6",
         "--triton-repo", str(tmp_path / "triton")]
    )  # fmt: skip
    printed = capsys.readouterr().out
    assert status == 0, printed
    assert "content-shaped (width 96, stride 8, sides 16..192)" in printed
    report = json.loads((tmp_path / "content.export.json").read_text())
    assert report["metadata"]["input_shape"]["target"] == 96
    # KITTI, 16:9 and 4:3 frames at target width 96, each rounded to the stride.
    assert list(report["parity_shapes"]) == ["96x32", "96x56", "96x72"]
    assert all(r["passed"] and r["steps"] == 6 for r in report["parity_shapes"].values())
    assert report["parity"]["passed"]
    assert "dims: -1" in (tmp_path / "triton" / "horizon" / "config.pbtxt").read_text()


def test_content_shaped_options_are_checked(
    tiny_checkpoint: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "c.onnx")
    cases = [
        (["--content-shaped", "--int8"], "--int8 with --content-shaped"),
        (["--content-shaped", "--shape-min", "48"], "multiples of the stride"),
        (["--content-shaped", "--shape-stride", "8", "--shape-min", "16", "--verify",
          "--verify-shapes", "96x30"], "--verify-shapes 96x30"),
        (["--content-shaped", "--shape-stride", "8", "--shape-min", "16", "--verify",
          "--verify-shapes", "96-32"], "expected WxH"),
    ]  # fmt: skip
    for extra, message in cases:
        assert cli.main(["--checkpoint", "x.pt", "--out", out, *extra]) == 2, extra
        assert message in capsys.readouterr().err, extra


def test_parse_shapes() -> None:
    assert cli.parse_shapes("448x128, 320x96") == [(448, 128), (320, 96)]
