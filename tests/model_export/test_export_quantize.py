"""int8: static QDQ quantisation keeps the contract, leaves the recurrent part fp32 by default,
stays close to fp32, and the comparison measures AUC against labels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from model_export.frames import FrameSet, concatenate, synthetic_set
from model_export.onnx_export import read_metadata
from model_export.quantize import (
    QuantizationError,
    compare_precision,
    quantize_int8,
    recurrent_nodes,
)


@pytest.fixture(scope="module")
def calibration() -> FrameSet:
    return concatenate([synthetic_set(12, 96, 48, seed=s) for s in (10, 11)])


@pytest.fixture(scope="module")
def int8_backbone(
    temporal_onnx: Path, calibration: FrameSet, tmp_path_factory: pytest.TempPathFactory
) -> Path:
    path = tmp_path_factory.mktemp("int8") / "tiny_int8.onnx"
    quantize_int8(temporal_onnx, path, calibration, scope="backbone")
    return path


def _quantized_consumers(proto: onnx.ModelProto) -> set[str]:
    """Ops whose inputs come through a DequantizeLinear (i.e. that run on int8 data)."""
    dequantized = {o for n in proto.graph.node if n.op_type == "DequantizeLinear" for o in n.output}
    return {n.op_type for n in proto.graph.node if any(i in dequantized for i in n.input)}


def test_int8_file_keeps_the_contract_and_says_int8(
    int8_backbone: Path, temporal_onnx: Path
) -> None:
    meta = read_metadata(int8_backbone)
    fp32 = read_metadata(temporal_onnx)
    assert meta.precision == "int8"
    assert meta.states == fp32.states and meta.input_width == fp32.input_width
    quant = meta.training["quantization"]
    assert quant["scope"] == "backbone" and quant["calibration_frames"] == 24
    proto = onnx.load(str(int8_backbone))
    assert [i.name for i in proto.graph.input] == [
        i.name for i in onnx.load(str(temporal_onnx)).graph.input
    ]
    assert "Conv" in _quantized_consumers(proto)


def test_backbone_scope_leaves_every_state_consumer_in_fp32(int8_backbone: Path) -> None:
    proto = onnx.load(str(int8_backbone))
    states = [s.input for s in read_metadata(int8_backbone).states]
    recurrent = set(recurrent_nodes(proto.graph, states))
    assert recurrent
    quantize_ops = {"QuantizeLinear", "DequantizeLinear"}
    assert not any(n.op_type in quantize_ops for n in proto.graph.node if n.name in recurrent)
    # No state tensor is ever quantised.
    assert not any(n.op_type == "QuantizeLinear" and n.input[0] in states for n in proto.graph.node)


def test_int8_stays_close_to_fp32(int8_backbone: Path, temporal_onnx: Path) -> None:
    frames = synthetic_set(10, 96, 48, seed=99)
    comparison = compare_precision(temporal_onnx, int8_backbone, frames)
    assert comparison.frames == 10
    assert comparison.max_le < 0.05  # the lines agree to a few percent of the image height
    assert comparison.auc_fp32 is not None and comparison.auc_int8 is not None
    assert comparison.auc_change == pytest.approx(comparison.auc_int8 - comparison.auc_fp32)
    d = comparison.to_dict()
    assert d["frames"] == 10 and "auc_change_points" in d


def test_all_scope_quantises_the_recurrent_part_too(
    temporal_onnx: Path, calibration: FrameSet, tmp_path: Path
) -> None:
    info = quantize_int8(temporal_onnx, tmp_path / "all.onnx", calibration, scope="all")
    assert info.excluded_nodes == 0
    proto = onnx.load(str(tmp_path / "all.onnx"))
    assert any(n.op_type == "QuantizeLinear" for n in proto.graph.node)


def test_percentile_calibration_narrows_the_ranges_that_outliers_widen(
    temporal_onnx: Path, calibration: FrameSet, tmp_path: Path
) -> None:
    def scales(path: Path) -> dict[str, float]:
        proto = onnx.load(str(path))
        values = {t.name: numpy_helper.to_array(t) for t in proto.graph.initializer}
        return {
            n.input[0]: float(values[n.input[1]])
            for n in proto.graph.node
            if n.op_type == "QuantizeLinear" and values[n.input[1]].size == 1
        }

    quantize_int8(temporal_onnx, tmp_path / "mm.onnx", calibration, scope="backbone")
    info = quantize_int8(
        temporal_onnx,
        tmp_path / "pc.onnx",
        calibration,
        scope="backbone",
        calibration_method="percentile",
    )
    assert info.to_dict()["calibration"].startswith("percentile")
    minmax, percentile = scales(tmp_path / "mm.onnx"), scales(tmp_path / "pc.onnx")
    shared = minmax.keys() & percentile.keys()
    assert shared
    # A percentile never widens a range, and on real activations it narrows some.
    assert all(percentile[k] <= minmax[k] * (1 + 1e-6) for k in shared)
    assert any(percentile[k] < minmax[k] * 0.999 for k in shared)
    with pytest.raises(QuantizationError, match="calibration"):
        quantize_int8(temporal_onnx, tmp_path / "x.onnx", calibration, calibration_method="entropy")


def test_wrong_calibration_size_and_scope_are_refused(temporal_onnx: Path, tmp_path: Path) -> None:
    with pytest.raises(QuantizationError, match="calibration frames"):
        quantize_int8(temporal_onnx, tmp_path / "x.onnx", synthetic_set(2, 64, 32))
    with pytest.raises(QuantizationError, match="scope"):
        quantize_int8(temporal_onnx, tmp_path / "x.onnx", synthetic_set(2, 96, 48), scope="lstm")


def test_recurrent_nodes_follow_the_state_downstream() -> None:
    nodes = [
        helper.make_node("Relu", ["image"], ["a"], name="trunk"),
        helper.make_node("Add", ["a", "h_in_0"], ["b"], name="gate"),
        helper.make_node("Relu", ["a"], ["c"], name="side"),
        helper.make_node("Mul", ["b", "c"], ["d"], name="head"),
    ]
    graph = helper.make_graph(
        nodes, "g", [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1])], []
    )
    assert recurrent_nodes(graph, ["h_in_0"]) == ["gate", "head"]
    assert recurrent_nodes(graph, []) == []


def test_single_frame_model_quantises_everything(single_onnx: Path, tmp_path: Path) -> None:
    info = quantize_int8(single_onnx, tmp_path / "s.onnx", synthetic_set(6, 96, 48))
    assert info.excluded_nodes == 0 and info.quantized_nodes > 0
    assert np.isfinite(
        compare_precision(single_onnx, tmp_path / "s.onnx", synthetic_set(3, 96, 48)).max_le
    )


def test_a_capped_calibration_keeps_spread_frames_with_their_own_sequence_state(
    temporal_onnx: Path, calibration: FrameSet
) -> None:
    from model_export.quantize import SequenceCalibrationReader

    full = SequenceCalibrationReader(temporal_onnx, calibration)
    capped = SequenceCalibrationReader(temporal_onnx, calibration, max_feeds=5)
    assert (len(full), len(capped)) == (24, 5)
    everything = [full.get_next() for _ in range(len(full))]
    kept = [capped.get_next() for _ in range(len(capped))]
    assert capped.get_next() is None
    for index, feed in zip([0, 6, 12, 17, 23], kept, strict=True):  # evenly spread, ends kept
        assert feed is not None and everything[index] is not None
        for name, value in feed.items():  # the image and the state built up to that frame
            np.testing.assert_array_equal(value, everything[index][name])
    states = [[v for k, v in feed.items() if k.startswith("h_in")] for feed in kept if feed]
    assert any(np.abs(v).max() > 0 for v in states[1])  # frame 6: mid-sequence, state built up
    assert all(np.abs(v).max() == 0 for v in states[2])  # frame 12 starts the second sequence


def test_the_first_convolutions_can_stay_fp32(
    temporal_onnx: Path, calibration: FrameSet, tmp_path: Path
) -> None:
    info = quantize_int8(
        temporal_onnx, tmp_path / "early.onnx", calibration, scope="all", keep_first_convs=2
    )
    assert (info.fp32_first_convs, info.excluded_nodes) == (2, 2)
    assert read_metadata(tmp_path / "early.onnx").training["quantization"]["fp32_first_convs"] == 2
    proto = onnx.load(str(tmp_path / "early.onnx"))
    dequantized = {o for n in proto.graph.node if n.op_type == "DequantizeLinear" for o in n.output}
    convs = [n for n in proto.graph.node if n.op_type == "Conv"]
    # the first two read fp32 tensors (no DequantizeLinear feeds them), the third reads int8 data
    assert [any(i in dequantized for i in c.input) for c in convs[:3]] == [False, False, True]
    with pytest.raises(QuantizationError, match="keep_first_convs"):
        quantize_int8(temporal_onnx, tmp_path / "x.onnx", calibration, keep_first_convs=-1)


def test_any_chosen_nodes_can_stay_fp32(
    temporal_onnx: Path, calibration: FrameSet, tmp_path: Path
) -> None:
    def last_conv(graph: onnx.GraphProto) -> list[str]:
        return [n.name for n in graph.node if n.op_type == "Conv"][-1:]

    info = quantize_int8(
        temporal_onnx, tmp_path / "late.onnx", calibration, scope="all", keep_fp32=last_conv
    )
    assert info.excluded_nodes == 1
    proto = onnx.load(str(tmp_path / "late.onnx"))
    dequantized = {o for n in proto.graph.node if n.op_type == "DequantizeLinear" for o in n.output}
    convs = [n for n in proto.graph.node if n.op_type == "Conv"]
    # its weights stay fp32 (an initializer, not a DequantizeLinear output); the first conv's do not
    assert [c.input[1] in dequantized for c in (convs[0], convs[-1])] == [True, False]
    with pytest.raises(QuantizationError, match="does not have"):
        quantize_int8(temporal_onnx, tmp_path / "x.onnx", calibration, keep_fp32=lambda g: ["nope"])
