"""Export of a quantisation-aware (QAT) checkpoint as a QDQ int8 graph, and the checks that go with it.

A QAT network (:mod:`horizon.models.quantized`, ``config.qat``) computes its trunk in fake int8.
Exported under :func:`horizon.models.quantized.export_mode`, each trunk conv becomes

    DequantizeLinear(x_uint8) , DequantizeLinear(w_int8, per-channel scale) -> Conv -> [Clip] ->
    QuantizeLinear -> DequantizeLinear -> ...

with every residual sum between ``DequantizeLinear`` and ``QuantizeLinear`` too, which onnxruntime's
graph optimiser fuses into ``QLinearConv`` and ``QLinearAdd`` (uint8 activations, int8 weights; the
float bias is quantised to int32 by onnxruntime at load). The ConvLSTMs, pooling and head stay
float. The file keeps the I/O contract and metadata of an fp32 export (explicit state tensors);
its ``precision`` is ``int8`` and ``training["quantization"]`` says how.

:func:`int8_kernels` reads the graph onnxruntime actually runs (``optimized_model_filepath``) and
counts which convolutions became int8 kernels; :func:`check_qat_parity` compares the file with the
torch fake-quant model it came from, step by step with the state fed back.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import onnx
import onnx_ir as ir  # onnxscript's IR (installed with it)
import onnxruntime as ort
from onnxscript import opset18
from torch import nn

from horizon.imaging import InputShape
from horizon.model_metadata import OFFSET_OUTPUT, SLOPE_OUTPUT, ModelMetadata
from horizon.models import quantized
from model_export.onnx_export import (
    DEFAULT_OPSET,
    ExportError,
    export_step_onnx,
    read_metadata,
)
from model_export.parity import (
    ParityReport,
    compare,
    cpu_session,
    onnx_trace,
    stream_batch,
    torch_trace,
)
from model_export.quantize import recurrent_nodes

# The tolerances of the QDQ file against the torch fake-quant model. The two round alike except
# where a value lies within float32 noise of a rounding boundary, or within onnxruntime's int32
# rounding of the bias (scale = input scale x weight scale): there one activation moves by one uint8
# step, and the following layers carry it forward. So the outputs get an absolute bound that still
# means something for a line (5e-3 of the image height is 1.1 px at 224 rows; 5e-3 rad is 0.29
# degrees), the state a looser one on the scaled difference of the fp32 check,
# |torch - onnx| / max(1, |torch|). Measured on the served weights (docs/models.md, QAT): omega
# 1.5e-3, theta 5.6e-4, states 0.071 over 16 steps x 2 streams.
QAT_OUTPUT_TOLERANCE = 5e-3
QAT_STATE_TOLERANCE = 0.15
QAT_SCHEME = (
    "quantisation-aware training: int8 per-channel symmetric weights, uint8 per-tensor asymmetric "
    "activations (calibrated, then frozen), BatchNorm folded; QDQ graph, onnxruntime QLinearConv"
)


op: Any = opset18  # onnxscript's per-op stubs do not type traced (symbolic) values


def _quantize_dequantize(x: Any, scale: float, zero_point: int) -> Any:
    s = op.Constant(value=ir.tensor(np.array(scale, dtype=np.float32)))
    z = op.Constant(value=ir.tensor(np.array(zero_point, dtype=np.uint8)))
    return op.DequantizeLinear(op.QuantizeLinear(x, s, z), s, z)


def _dequantize_weight(weight_int8: Any, scale: Any) -> Any:
    return op.DequantizeLinear(weight_int8, scale, axis=0)


def translations() -> dict[Any, Any]:
    """The exporter's ``custom_translation_table`` for :mod:`horizon.models.quantized`'s ops."""
    import torch

    return {
        torch.ops.horizon.quantize_dequantize.default: _quantize_dequantize,
        torch.ops.horizon.dequantize_weight.default: _dequantize_weight,
    }


def quantization_summary(model: nn.Module) -> dict[str, object]:
    """What the int8 file's metadata records about its quantisation (``training["quantization"]``)."""
    convs = quantized.quantized_convs(model)
    return {
        "scheme": QAT_SCHEME,
        "scope": "trunk (backbone and 1x1 reduction); recurrent part and head fp32",
        "int8_convs": len(convs),
        "activation_quantizers": len(quantized.activation_quantizers(model)),
    }


def export_qat_step(
    model: Any,
    path: str | os.PathLike[str],
    metadata: ModelMetadata,
    *,
    opset: int = DEFAULT_OPSET,
    input_shape: InputShape | None = None,
) -> Path:
    """Export one step of a calibrated QAT network as a QDQ int8 graph.

    Args:
        model: a :class:`horizon.models.HorizonNet` with ``config.qat``.
        path: the ``.onnx`` file to write.
        metadata: the fp32 export's metadata for ``model``; the file gets it with ``precision``
            ``int8`` and :func:`quantization_summary` under ``training["quantization"]``.
        opset: ONNX opset (>= 18).
        input_shape: export content-shaped with this shape rule (a dynamic height and width,
            as :func:`model_export.onnx_export.export_step_onnx`); ``None`` fixes the input at
            the model's size. The quantisation is per tensor, so one set of ranges serves
            every shape.

    Raises:
        ExportError: when the model is not quantisation-aware or not calibrated, or the export
            fails its contract.
    """
    from horizon.models.errors import ModelError

    if not getattr(model.config, "qat", False):
        raise ExportError(f"{model.config.name}: not a QAT network (config.qat is false)")
    training = dict(metadata.training)
    training["quantization"] = quantization_summary(model)
    int8_meta = dataclasses.replace(metadata, precision="int8", training=training)
    model.eval()
    try:
        with quantized.export_mode(model):
            return export_step_onnx(
                model,
                path,
                metadata=int8_meta,
                opset=opset,
                input_shape=input_shape,
                translations=translations(),
            )
    except ModelError as exc:
        raise ExportError(str(exc)) from exc


@dataclass(frozen=True)
class Int8Kernels:
    """Which convolutions onnxruntime runs as int8 kernels in a file's optimised graph.

    Attributes:
        qlinear_convs: ``QLinearConv`` nodes (int8 convolutions).
        float_convs: fp32 ``Conv`` nodes left.
        float_trunk_convs: names of the fp32 ``Conv`` nodes that do not depend on a state input
            (that is, in the trunk): empty for a fully int8 trunk.
        qlinear_adds: ``QLinearAdd`` nodes (int8 residual sums).
        source_convs: ``Conv`` nodes of the file itself, before optimisation.
    """

    qlinear_convs: int
    float_convs: int
    float_trunk_convs: tuple[str, ...]
    qlinear_adds: int
    source_convs: int

    def to_dict(self) -> dict[str, object]:
        return {
            "qlinear_convs": self.qlinear_convs,
            "float_convs": self.float_convs,
            "float_trunk_convs": list(self.float_trunk_convs),
            "qlinear_adds": self.qlinear_adds,
            "source_convs": self.source_convs,
        }


def optimized_graph(path: str | os.PathLike[str]) -> onnx.ModelProto:
    """The graph onnxruntime's CPU provider runs for ``path`` after its extended optimisations
    (the QDQ fusions; the layout rewrites of the ``all`` level are left out, so it stays ONNX)."""
    with tempfile.TemporaryDirectory(prefix="horizon-ort-") as work:
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
        options.intra_op_num_threads = 1
        options.optimized_model_filepath = os.path.join(work, "optimized.onnx")
        ort.InferenceSession(os.fspath(path), options, providers=["CPUExecutionProvider"])
        return onnx.load(options.optimized_model_filepath)


def int8_kernels(path: str | os.PathLike[str]) -> Int8Kernels:
    """Count the int8 and fp32 convolutions onnxruntime runs for the file at ``path``."""
    metadata = read_metadata(path)
    source = onnx.load(os.fspath(path))
    graph = optimized_graph(path).graph
    recurrent = set(recurrent_nodes(graph, [s.input for s in metadata.states]))
    float_convs = [n.name for n in graph.node if n.op_type == "Conv"]
    return Int8Kernels(
        qlinear_convs=sum(1 for n in graph.node if n.op_type == "QLinearConv"),
        float_convs=len(float_convs),
        float_trunk_convs=tuple(name for name in float_convs if name not in recurrent),
        qlinear_adds=sum(1 for n in graph.node if n.op_type == "QLinearAdd"),
        source_convs=sum(1 for n in source.graph.node if n.op_type == "Conv"),
    )


def unquantized_trunk_convs(proto: onnx.ModelProto, state_inputs: Sequence[str]) -> list[str]:
    """Names of the trunk's ``Conv`` nodes (not downstream of a state input) whose activation or
    weight input does not come from a ``DequantizeLinear`` (of an int8 constant, for the weight)."""
    producers = {output: node for node in proto.graph.node for output in node.output}
    constants = {i.name: i for i in proto.graph.initializer}
    recurrent = set(recurrent_nodes(proto.graph, list(state_inputs)))
    missing = []
    for node in proto.graph.node:
        if node.op_type != "Conv" or node.name in recurrent:
            continue
        activation, weight = (producers.get(name) for name in node.input[:2])
        weight_int8 = (
            weight is not None
            and weight.op_type == "DequantizeLinear"
            and weight.input[0] in constants
            and constants[weight.input[0]].data_type == onnx.TensorProto.INT8
        )
        if activation is None or activation.op_type != "DequantizeLinear" or not weight_int8:
            missing.append(node.name)
    return missing


@dataclass(frozen=True)
class QatParity:
    """The QDQ file against the torch fake-quant model: :class:`ParityReport` of the run (its
    ``tolerance`` the state's) judged by :data:`QAT_OUTPUT_TOLERANCE` on omega and theta (absolute)
    and :data:`QAT_STATE_TOLERANCE` on the states (scaled)."""

    report: ParityReport
    output_tolerance: float = QAT_OUTPUT_TOLERANCE
    state_tolerance: float = QAT_STATE_TOLERANCE

    @property
    def worst_output(self) -> float:
        return max(self.report.max_abs[OFFSET_OUTPUT], self.report.max_abs[SLOPE_OUTPUT])

    @property
    def worst_state(self) -> float:
        states = [v for k, v in self.report.max_scaled.items() if k not in _OUTPUTS]
        return max(states, default=0.0)

    @property
    def passed(self) -> bool:
        worst = (self.worst_output, self.worst_state)
        return (
            bool(np.all(np.isfinite(worst)))
            and self.worst_output <= self.output_tolerance
            and self.worst_state <= self.state_tolerance
        )

    def format(self) -> str:
        verdict = "PASS" if self.passed else "FAIL"
        lines = self.report.format().splitlines()[1:]
        head = (
            f"parity with the torch fake-quant model {verdict}: {self.report.steps} steps x "
            f"{self.report.batch} streams, omega/theta max |torch - onnx| {self.worst_output:.3g} "
            f"(tolerance {self.output_tolerance:g}), states max scaled {self.worst_state:.3g} "
            f"(tolerance {self.state_tolerance:g})"
        )
        return "\n".join([head, *lines])

    def to_dict(self) -> dict[str, object]:
        return {
            **self.report.to_dict(),
            "rule": "omega, theta: |torch - onnx| <= output_tolerance; states: |torch - onnx| <= "
            "state_tolerance * max(1, |torch|); torch fake-quant model in float32",
            "output_tolerance": self.output_tolerance,
            "state_tolerance": self.state_tolerance,
            "worst_output": self.worst_output,
            "worst_state": self.worst_state,
            "tolerance": None,
            "passed": self.passed,
        }


_OUTPUTS = (OFFSET_OUTPUT, SLOPE_OUTPUT)


def check_qat_parity(
    model: nn.Module,
    onnx_path: str | os.PathLike[str],
    frames: npt.NDArray[np.uint8],
    *,
    streams: int = 2,
    threads: int | None = None,
) -> QatParity:
    """The torch fake-quant model (float32, the reference) against the QDQ file over ``frames``
    (T, H, W, 3) uint8, step by step with the state fed back (see :class:`QatParity`)."""
    metadata = read_metadata(onnx_path)
    batches = stream_batch(frames, streams)
    session = cpu_session(onnx_path, threads)
    reference = torch_trace(model, metadata, batches)
    exported = onnx_trace(session, metadata, batches)
    return QatParity(compare(reference, exported, QAT_STATE_TOLERANCE))
