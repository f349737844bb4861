"""QAT export: a QDQ graph whose whole trunk onnxruntime runs as int8, in parity with torch."""

from __future__ import annotations

import json
from pathlib import Path

import onnx
import pytest
import torch
from sequence_controls import assert_controls_start_and_hold

from horizon.imaging import InputShape
from horizon.models import create_model, quantized, save_checkpoint
from model_export import cli
from model_export.frames import synthetic_frames
from model_export.onnx_export import build_metadata, read_input_shape, read_metadata
from model_export.parity import compare, cpu_session, onnx_trace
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


def calibrated(width: int, height: int) -> torch.nn.Module:
    """A tiny QAT network at ``width x height``, its ranges observed on 8 synthetic frames."""
    torch.manual_seed(0)
    options = {**TINY, "input_width": width, "input_height": height}
    model = create_model("naive_effnet", **options, qat=True).eval()
    frames, _ = synthetic_frames(8, width, height)
    batch = torch.from_numpy(frames).permute(0, 3, 1, 2).float().reshape(2, 4, 3, height, width)
    with quantized.observing(model), torch.no_grad():
        model(batch)
    quantized.freeze(model)
    return model


@pytest.fixture(scope="module")
def qat_model() -> torch.nn.Module:
    return calibrated(64, 32)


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


@pytest.fixture(scope="module")
def content_qat(tmp_path_factory: pytest.TempPathFactory) -> tuple[torch.nn.Module, Path, dict]:
    """A 96x64 QAT network exported content-shaped by the verb (sides of at least two strides,
    64 pixels for this trunk), its parity checked on synthetic frames; with its report."""
    folder = tmp_path_factory.mktemp("qat_content")
    model = calibrated(96, 64)
    checkpoint = save_checkpoint(folder / "qat.pt", model, epoch=1)
    out = folder / "qat_content.onnx"
    argv = ["--checkpoint", str(checkpoint), "--out", str(out), "--verify", "--threads", "1"]
    argv += ["--content-shaped", "--verify-frames", "synth:4", "--verify-steps", "4"]
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(folder)  # the shapes' parity frames: synthetic, not data_cache's
        triton = ["--triton-repo", str(folder / "triton")]
        assert cli.main([*argv, "--verify-shapes", "96x64", *triton]) == 0
    return model, out, json.loads((folder / "qat_content.export.json").read_text())


def test_a_shape_the_rule_never_takes_is_refused_before_the_export(tmp_path: Path) -> None:
    checkpoint = save_checkpoint(tmp_path / "qat.pt", calibrated(96, 64), epoch=1)
    out = tmp_path / "never.onnx"
    argv = ["--checkpoint", str(checkpoint), "--out", str(out), "--verify", "--content-shaped"]
    with pytest.raises(cli.ExportError, match="multiple of 32"):
        cli.run(cli.build_parser().parse_args([*argv, "--verify-shapes", "160x48"]))
    assert not out.exists()


def test_a_content_shaped_qat_export_is_int8_with_the_rule_and_matches_torch(
    content_qat: tuple[torch.nn.Module, Path, dict],
) -> None:
    _, out, report = content_qat
    assert report["parity"]["passed"] and report["parity_shapes"]["96x64"]["passed"]
    assert report["int8_kernels"]["float_trunk_convs"] == []
    assert read_input_shape(out) == InputShape("width", 96)
    assert read_metadata(out).precision == "int8"


def test_the_triton_repository_of_a_qat_file_honours_start_and_ready_at_any_shape(
    content_qat: tuple[torch.nn.Module, Path, dict],
) -> None:
    _, out, report = content_qat
    triton_model = Path(report["triton"]) / "1" / "model.onnx"
    assert_controls_start_and_hold(triton_model, out, 160, 64)


@pytest.mark.parametrize("shape", [(96, 64), (160, 64)])
def test_the_content_shaped_int8_graph_computes_what_a_fixed_one_at_that_shape_does(
    content_qat: tuple[torch.nn.Module, Path, dict], shape: tuple[int, int], tmp_path: Path
) -> None:
    # The fake-quant ranges are per tensor and the weights do not depend on the input size, so
    # the same network built at another size exports the fixed graph of that shape.
    model, content, _ = content_qat
    width, height = shape
    options = {**TINY, "input_width": width, "input_height": height}
    sized = create_model("naive_effnet", **options, qat=True)
    sized.load_state_dict(model.state_dict())
    fixed = export_qat_step(sized.eval(), tmp_path / "fixed.onnx", build_metadata(sized))
    metadata = read_metadata(content)
    frames, _ = synthetic_frames(6, width, height, seed=9)
    batches = frames.reshape(3, 2, height, width, 3)
    traces = [onnx_trace(cpu_session(path, 1), metadata, batches) for path in (content, fixed)]
    assert compare(*traces).worst == 0.0  # the same kernels on the same numbers
    assert traces[0].values[metadata.states[0].output].shape[3:] == (height // 32, width // 32)


def test_an_uncalibrated_or_float_checkpoint_is_refused(tmp_path: Path) -> None:
    raw = create_model("naive_effnet", **TINY, qat=True)
    checkpoint = save_checkpoint(tmp_path / "raw.pt", raw)
    assert cli.main(["--checkpoint", str(checkpoint), "--out", str(tmp_path / "x.onnx")]) == 2
    float_model = create_model("naive_effnet", **TINY)
    float_checkpoint = save_checkpoint(tmp_path / "float.pt", float_model)
    argv = ["--checkpoint", str(float_checkpoint), "--out", str(tmp_path / "y.onnx")]
    assert cli.main([*argv, "--qat-compare", str(tmp_path / "z.onnx")]) == 2
    assert not (tmp_path / "y.onnx").exists()
