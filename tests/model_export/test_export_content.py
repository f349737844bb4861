"""Content-shaped export: one graph with a dynamic height and width (stride multiples), the shape
rule in its metadata, parity with torch at every shape, the same numbers as the fixed export at the
reference shape, and EfficientNet's "SAME" padding traced symbolically."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from torch import nn

from horizon.imaging import InputShape
from horizon.models.efficientnet import SameConv2d
from model_export.frames import synthetic_frames
from model_export.golden import (
    CONTENT_INPUT_SHAPE,
    TinyConfig,
    TinyHorizonNet,
    tiny_content_model,
)
from model_export.onnx_export import (
    ExportError,
    check_contract,
    export_step_onnx,
    get_metadata,
    read_input_shape,
    read_metadata,
    read_raw_metadata,
    set_metadata,
    state_shapes_at,
    zero_state,
)
from model_export.parity import check_parity_shapes

RULE = CONTENT_INPUT_SHAPE
SHAPES = ((96, 32), (48, 24), (64, 64), (96, 48))


@pytest.fixture(scope="module")
def content_onnx(content_golden: tuple[Path, Path]) -> Path:
    return content_golden[0]


def test_height_width_and_state_dims_are_symbolic(content_onnx: Path) -> None:
    session = ort.InferenceSession(str(content_onnx), providers=["CPUExecutionProvider"])
    image = session.get_inputs()[0]
    assert image.name == "image" and image.shape[3] == 3
    assert all(isinstance(d, str) for d in image.shape[:3]), image.shape
    for value in [*session.get_inputs()[1:], *session.get_outputs()[2:]]:
        assert value.shape[1] == 4 and all(isinstance(d, str) for d in value.shape[2:]), value


def test_metadata_records_the_rule_and_keeps_the_reference(content_onnx: Path) -> None:
    assert read_input_shape(content_onnx) == RULE
    document = json.loads(read_raw_metadata(content_onnx))
    assert document["input_shape"]["mode"] == "width" and document["input_shape"]["stride"] == 8
    meta = read_metadata(content_onnx)
    assert (meta.input_width, meta.input_height, meta.fit) == (96, 48, "letterbox")
    assert [s.shape for s in meta.states] == [(4, 6, 12)] * 2


def test_fixed_exports_have_no_rule(temporal_onnx: Path) -> None:
    assert read_input_shape(temporal_onnx) is None
    assert "input_shape" not in json.loads(read_raw_metadata(temporal_onnx))


def test_parity_with_torch_at_every_shape(content_onnx: Path) -> None:
    frames = {shape: synthetic_frames(8, *shape, seed=3)[0] for shape in SHAPES}
    reports = check_parity_shapes(tiny_content_model(), content_onnx, frames)
    assert list(reports) == list(SHAPES)
    for shape, report in reports.items():
        assert report.passed, (shape, report.format())


def test_reference_shape_matches_the_fixed_export(
    single_content_onnx: Path, single_onnx: Path
) -> None:
    frames, _ = synthetic_frames(4, 96, 48, seed=5)
    runs = []
    for path in (single_content_onnx, single_onnx):
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        runs.append(
            np.stack([np.concatenate(session.run(None, {"image": f[None]})) for f in frames])
        )
    np.testing.assert_allclose(runs[0], runs[1], rtol=0, atol=1e-6)


def test_state_shapes_scale_with_the_input(content_onnx: Path) -> None:
    meta = read_metadata(content_onnx)
    assert state_shapes_at(meta) == [(4, 6, 12)] * 2
    assert state_shapes_at(meta, 48, 24) == [(4, 3, 6)] * 2
    assert [z.shape for z in zero_state(meta, 2, 96, 32)] == [(2, 4, 4, 12)] * 2
    with pytest.raises(ExportError, match="multiple"):
        state_shapes_at(meta, 50, 24)


def test_rewriting_the_metadata_keeps_the_rule(content_onnx: Path) -> None:
    proto = onnx.load(str(content_onnx))
    meta = get_metadata(proto)
    set_metadata(proto, dataclasses.replace(meta, precision="int8"))
    check_contract(proto, dataclasses.replace(meta, precision="int8"))
    entry = next(p.value for p in proto.metadata_props if p.key == "horizon")
    assert InputShape.from_metadata_json(entry) == RULE
    assert json.loads(entry)["precision"] == "int8"


def test_contract_rejects_a_fixed_graph_claiming_a_rule(temporal_onnx: Path) -> None:
    proto = onnx.load(str(temporal_onnx))
    meta = get_metadata(proto)
    set_metadata(proto, meta, RULE)
    with pytest.raises(ExportError, match="image: shape"):
        check_contract(proto, meta)


@pytest.mark.parametrize(
    ("config", "rule", "message"),
    [
        (TinyConfig(name="odd", input_width=100), RULE, "not a multiple"),
        (TinyConfig(name="t"), InputShape("width", 96, stride=8, min_side=8), "2 strides"),
        (TinyConfig(name="t"), InputShape("width", 96, stride=16, min_side=32), "not at stride"),
    ],
)
def test_models_that_cannot_be_content_shaped_are_refused(
    config: TinyConfig, rule: InputShape, message: str, tmp_path: Path
) -> None:
    with pytest.raises(ExportError, match=message):
        export_step_onnx(TinyHorizonNet(config).eval(), tmp_path / "x.onnx", input_shape=rule)


def test_memoryless_models_export_content_shaped(
    tiny_single: TinyHorizonNet, single_content_onnx: Path
) -> None:
    frames = {shape: synthetic_frames(3, *shape, seed=1)[0] for shape in ((96, 32), (160, 64))}
    for shape, report in check_parity_shapes(tiny_single, single_content_onnx, frames).items():
        assert report.passed, (shape, report.format())


class _SameStack(nn.Module):
    """EfficientNet's stride-2 "SAME" convs (kernel 3 and 5) and a stride-1 one."""

    def __init__(self) -> None:
        super().__init__()
        self.convs = nn.Sequential(
            SameConv2d(3, 4, 3, stride=2), SameConv2d(4, 4, 5, stride=2, groups=4),
            SameConv2d(4, 4, 3, stride=2), SameConv2d(4, 4, 5, stride=2, groups=4),
            SameConv2d(4, 6, 3, stride=2), SameConv2d(6, 6, 3, groups=6),
        )  # fmt: skip

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.convs(x)  # type: ignore[no-any-return]


def test_same_padding_traced_symbolically_matches_eager_at_stride_multiples(
    tmp_path: Path,
) -> None:
    torch.manual_seed(0)
    net = _SameStack().eval()
    rows, columns = torch.export.Dim("hs", min=2, max=28), torch.export.Dim("ws", min=2, max=28)
    example = torch.rand(2, 3, 64, 96)
    with torch.no_grad():
        program = torch.onnx.export(
            net, (example,), dynamo=True, input_names=["x"],
            dynamic_shapes=({2: 32 * rows, 3: 32 * columns},),
        )  # fmt: skip
    assert program is not None
    path = tmp_path / "same.onnx"
    program.save(str(path))
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for height, width in ((64, 96), (128, 448), (96, 320), (224, 448)):
        x = torch.rand(2, 3, height, width)
        with torch.no_grad():
            expected = net(x).numpy()
        (got,) = session.run(None, {"x": x.numpy()})
        assert got.shape == expected.shape == (2, 6, height // 32, width // 32)
        np.testing.assert_allclose(got, expected, atol=1e-5)


@pytest.mark.slow
def test_the_default_preset_exports_content_shaped(tmp_path: Path) -> None:
    from horizon.models import create_model

    model = create_model("tchl_effnet", init="random").eval()
    rule = InputShape("width", 448)
    path = export_step_onnx(model, tmp_path / "effnet.onnx", input_shape=rule)
    frames = {shape: synthetic_frames(3, *shape, seed=2)[0] for shape in ((448, 128), (320, 96))}
    for shape, report in check_parity_shapes(model, path, frames).items():
        assert report.passed, (shape, report.format())


def test_static_int8_refuses_a_content_shaped_file(content_onnx: Path, tmp_path: Path) -> None:
    from model_export.frames import synthetic_set
    from model_export.quantize import QuantizationError, quantize_int8

    with pytest.raises(QuantizationError, match="content-shaped"):
        quantize_int8(content_onnx, tmp_path / "int8.onnx", synthetic_set(2, 96, 48))


def test_a_content_trained_checkpoint_exports_at_its_rule(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from model_export.cli import build_parser, input_shape_of

    model = tiny_content_model()  # reference 96x32
    trained = ["area", "3072"]

    def rule(*argv: str) -> InputShape | None:
        args = build_parser().parse_args(["--preset", "x", "--out", "x.onnx", *argv])
        return input_shape_of(args, model, trained)

    shaped = rule("--content-shaped", "--shape-stride", "8", "--shape-min", "16")
    assert shaped is not None and (shaped.mode, shaped.target) == ("area", 3072)
    assert capsys.readouterr().err == ""
    other = rule("--content-shaped", "--shape-mode", "width", "--shape-stride", "8")
    assert other is not None and (other.mode, other.target) == ("width", 96)
    assert "trained at area 3072" in capsys.readouterr().err
    with pytest.raises(ExportError, match="--content-shaped"):
        rule()
