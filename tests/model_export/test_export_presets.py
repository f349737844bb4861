"""The real networks of horizon.models export with parity: every kind of network (the default's
architecture, its naive-residual variant, the twin, the ResNet and the TCN) at a small input, and
a real full-size checkpoint end to end (slow)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from horizon.models import create_model, save_checkpoint
from model_export.frames import synthetic_frames
from model_export.onnx_export import export_step_onnx, read_metadata
from model_export.parity import MIN_STEPS, check_parity


def _parity(name: str, tmp_path: Path, steps: int = MIN_STEPS, **overrides: object) -> None:
    model = create_model(name, init="random", **overrides).eval()
    config = model.config
    path = export_step_onnx(model, tmp_path / f"{name}.onnx")
    meta = read_metadata(path)
    assert meta.preset == name
    assert [s.shape for s in meta.states] == [
        tuple(s) for s in model.state_shapes(config.input_height, config.input_width)
    ]
    frames, _ = synthetic_frames(steps, config.input_width, config.input_height, seed=1)
    report = check_parity(model, path, frames)
    assert report.passed, report.format()


# the default's cell and the naive residual one (stage 10 of docs/results/campaign.md)
@pytest.mark.parametrize("name", ["tchl_effnet", "naive_effnet"])
def test_temporal_effnet_architectures_at_a_small_input(name: str, tmp_path: Path) -> None:
    _parity(name, tmp_path, steps=16, input_width=128, input_height=64)


# The other kinds at a small input too: the default's full-size export is the end-to-end test below
# (issue 32: the four full-size exports took 285 s, 29 % of make test, and covered the same graphs)
@pytest.mark.parametrize("name", ["single_effnet", "tchl_resnet18", "tcn_effnet_1335"])
def test_other_presets_at_a_small_input(name: str, tmp_path: Path) -> None:
    _parity(name, tmp_path, steps=16, input_width=128, input_height=64)


# the deeper trunk of the family (backbone=effnet_lite1) under the default's architecture
def test_a_lite1_trunk_exports_with_parity(tmp_path: Path) -> None:
    _parity(
        "naive_effnet",
        tmp_path,
        steps=16,
        input_width=128,
        input_height=64,
        backbone="effnet_lite1",
    )


@pytest.mark.slow
def test_export_a_real_checkpoint_end_to_end(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from model_export.cli import main

    model = create_model("tchl_effnet")
    checkpoint = save_checkpoint(
        tmp_path / "best.pt", model, epoch=1, train_mean={"offset": 0.0}, optimizer={"x": 1}
    )
    out = tmp_path / "default.onnx"
    status = main(
        [
            "--checkpoint", str(checkpoint), "--out", str(out), "--verify",
            "--int8", "--calibration", "synth:40", "--keep-int8", "--triton-repo", str(tmp_path / "tr"),
        ]
    )  # fmt: skip
    printed = capsys.readouterr().out
    assert status == 0, printed
    assert out.stat().st_size < 25e6
    meta = read_metadata(out)
    assert meta.training["train_mean"] == {"offset": 0.0} and meta.training["epoch"] == 1
    report = json.loads((tmp_path / "default.export.json").read_text())
    assert report["parity"]["worst"] <= 1e-4
