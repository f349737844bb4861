"""QAT export: a QDQ graph whose whole trunk onnxruntime runs as int8, in parity with torch."""

from __future__ import annotations

import json
from pathlib import Path

import onnx
import pytest
import torch

from horizon.models import create_model, quantized, save_checkpoint
from model_export import cli
from model_export.frames import synthetic_frames
from model_export.onnx_export import build_metadata, read_metadata
from model_export.qat import (
    check_qat_parity,
    export_qat_step,
    int8_kernels,
    unquantized_trunk_convs,
)

# Each export of the (full-size) EfficientNet-Lite0 trunk takes 15-20 s on one loaded core.
pytestmark = pytest.mark.slow

TINY = {"init": "random", "input_width": 64, "input_height": 32, "hidden": 8, "head_hidden": 16}
TRUNK_CONVS = 49  # stem, 16 MBConv blocks (the first without expansion), the 1x1 reduction
RECURRENT_CONVS = 4  # two ConvLSTM layers: gates and output projection


@pytest.fixture(scope="module")
def qat_model() -> torch.nn.Module:
    torch.manual_seed(0)
    model = create_model("naive_effnet", **TINY, qat=True).eval()
    frames, _ = synthetic_frames(8, 64, 32)
    batch = torch.from_numpy(frames).permute(0, 3, 1, 2).float().reshape(2, 4, 3, 32, 64)
    with quantized.observing(model), torch.no_grad():
        model(batch)
    quantized.freeze(model)
    return model


@pytest.fixture(scope="module")
def qat_onnx(qat_model: torch.nn.Module, tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("qat")
    return export_qat_step(qat_model, folder / "qat.onnx", build_metadata(qat_model))


def test_every_trunk_conv_has_quantised_inputs_and_runs_as_int8(qat_onnx: Path) -> None:
    proto = onnx.load(qat_onnx)
    states = [s.input for s in read_metadata(qat_onnx).states]
    convs = [n for n in proto.graph.node if n.op_type == "Conv"]
    assert len(convs) == TRUNK_CONVS + RECURRENT_CONVS
    assert unquantized_trunk_convs(proto, states) == []
    kernels = int8_kernels(qat_onnx)
    assert kernels.float_trunk_convs == ()
    assert (kernels.qlinear_convs, kernels.float_convs) == (TRUNK_CONVS, RECURRENT_CONVS)
    assert kernels.qlinear_adds == 9  # every residual sum of the trunk


def test_the_file_keeps_the_fp32_contract_and_says_int8(
    qat_model: torch.nn.Module, qat_onnx: Path
) -> None:
    metadata = read_metadata(qat_onnx)
    assert metadata.precision == "int8"
    assert metadata.training["quantization"]["int8_convs"] == TRUNK_CONVS
    proto = onnx.load(qat_onnx)
    reference = build_metadata(qat_model)
    assert [i.name for i in proto.graph.input] == ["image"] + [s.input for s in reference.states]
    assert metadata.states == reference.states


def test_onnxruntime_matches_the_torch_fake_quant_model(
    qat_model: torch.nn.Module, qat_onnx: Path
) -> None:
    frames, _ = synthetic_frames(8, 64, 32, seed=5)
    parity = check_qat_parity(qat_model, qat_onnx, frames, threads=1)
    assert parity.passed, parity.format()


def test_the_export_verb_writes_and_verifies_a_qat_checkpoint(
    qat_model: torch.nn.Module, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    checkpoint = save_checkpoint(tmp_path / "qat.pt", qat_model, epoch=1)
    out = tmp_path / "qat.onnx"
    argv = ["--checkpoint", str(checkpoint), "--out", str(out), "--verify", "--threads", "1"]
    assert cli.main([*argv, "--verify-frames", "synth:6", "--verify-steps", "6"]) == 0
    report = json.loads((tmp_path / "qat.export.json").read_text())
    assert report["parity"]["passed"] and report["int8_kernels"]["float_trunk_convs"] == []
    assert "int8 (QLinearConv)" in capsys.readouterr().out

    assert cli.main([*argv[:4], "--int8"]) == 2
    assert "drop --int8" in capsys.readouterr().err
    assert cli.main([*argv[:4], "--content-shaped"]) == 2


def test_an_uncalibrated_or_float_checkpoint_is_refused(tmp_path: Path) -> None:
    raw = create_model("naive_effnet", **TINY, qat=True)
    checkpoint = save_checkpoint(tmp_path / "raw.pt", raw)
    assert cli.main(["--checkpoint", str(checkpoint), "--out", str(tmp_path / "x.onnx")]) == 2
    float_model = create_model("naive_effnet", **TINY)
    float_checkpoint = save_checkpoint(tmp_path / "float.pt", float_model)
    argv = ["--checkpoint", str(float_checkpoint), "--out", str(tmp_path / "y.onnx")]
    assert cli.main([*argv, "--qat-compare", str(tmp_path / "z.onnx")]) == 2
    assert not (tmp_path / "y.onnx").exists()
