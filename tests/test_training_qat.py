"""``horizon train --qat``: calibration before the first step, a QAT checkpoint that resumes exactly."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tiny_data import write_tiny_dataset

from horizon import training
from horizon.models import load_checkpoint, quantized

TINY_MODEL = ["input_width=64", "input_height=32", "hidden=8", "head_hidden=16", "init=random"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("tiny_qat")
    write_tiny_dataset(root / "train", sequences=2, frames=12, seed=0)
    return root


def _argv(tiny: Path, out: Path, *extra: str) -> list[str]:
    return [
        "--preset", "naive_effnet",
        "--data", str(tiny / "train"),
        "--epochs", "1",
        "--out", str(out),
        "--batch-sequences", "2",
        "--clip-length", "2",
        "--clips-per-epoch", "6",
        "--workers", "0",
        "--threads", "1",
        "--optimizer", "adamw",
        "--lr", "1e-4",
        "--quiet",
        *extra,
    ]  # fmt: skip


def test_qat_from_a_float_checkpoint_calibrates_trains_and_resumes_exactly(
    tiny: Path, tmp_path: Path
) -> None:
    float_run = tmp_path / "float"
    model_options = ["--model-option", *TINY_MODEL]
    assert training.main(_argv(tiny, float_run, *model_options, "--max-steps", "1")) == 0
    start = ["--init-from", str(float_run / "last.pt"), "--qat", "--qat-calibration-steps", "2"]

    straight = tmp_path / "straight"
    assert training.main(_argv(tiny, straight, *start)) == 0
    model, extra = load_checkpoint(straight / "last.pt")
    assert model.config.qat and quantized.is_calibrated(model) and extra["global_step"] == 3
    assert "--qat: 59 activation ranges calibrated on 2 batches" in (
        (straight / "train.log").read_text()
    )

    stopped = tmp_path / "stopped"
    assert training.main(_argv(tiny, stopped, *start, "--max-steps", "1")) == 0
    assert training.main(_argv(tiny, stopped, *start, "--resume")) == 0
    resumed, _ = load_checkpoint(stopped / "last.pt")
    for key, value in model.state_dict().items():
        assert torch.equal(value, resumed.state_dict()[key]), key

    with pytest.raises(training.TrainingError, match="qat"):
        training.main(_argv(tiny, stopped, *start[:2], "--resume"))  # without --qat


def test_qat_refuses_a_trunk_it_cannot_quantise(tiny: Path, tmp_path: Path) -> None:
    argv = _argv(tiny, tmp_path / "resnet", "--qat", "--model-option", *TINY_MODEL)
    argv[argv.index("naive_effnet")] = "tchl_resnet18"
    with pytest.raises(training.TrainingError, match="EfficientNet-Lite trunk"):
        training.main(argv)
    with pytest.raises(training.TrainingError, match="at least one batch"):
        training.main([*argv, "--qat-calibration-steps", "0"])
