"""Probe: which part of the trunk costs int8 its accuracy? Quantise all of an exported step except a
chosen group of nodes, then compare with fp32 on labelled validation frames (as `horizon export
--int8` qualifies a copy: AUC change and mean L_e between the two).

Groups: ``none`` (scope "all"), ``depthwise`` (every grouped Conv), ``first:N`` (the first N Convs:
the stem and early blocks), ``last:N`` (the last N Convs before the first state-consuming node: the
trunk's end and the reduction), ``recurrent`` (scope "backbone"); ``A+B`` is the union of two groups.

Usage: python docs/results/probes/int8_exclude.py MODEL.onnx --calibration SPEC --eval-frames SPEC
    --groups none depthwise first:8 last:4 [--out runs/probe/int8]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
from onnxruntime.quantization.shape_inference import quant_pre_process

from model_export.frames import parse_frame_spec
from model_export.onnx_export import get_metadata, session_inputs, zero_state
from model_export.quantize import (
    SequenceCalibrationReader,
    _name_nodes,
    compare_precision,
    recurrent_nodes,
)


def group_nodes(graph: onnx.GraphProto, group: str, states: list[str]) -> list[str]:
    if "+" in group:  # a union, e.g. first:6+recurrent
        names = [n for part in group.split("+") for n in group_nodes(graph, part, states)]
        return list(dict.fromkeys(names))
    convs = [n for n in graph.node if n.op_type == "Conv"]
    recurrent = recurrent_nodes(graph, states)
    if group == "none":
        return []
    if group == "recurrent":
        return recurrent
    if group == "depthwise":
        return [n.name for n in convs if any(a.name == "group" and a.i > 1 for a in n.attribute)]
    kind, _, count = group.partition(":")
    if kind == "convs":  # convs:A-B, the Convs with 0-based graph-order index A <= i < B
        start, _, stop = count.partition("-")
        return [n.name for n in convs[int(start) : int(stop)]]
    if kind == "first":
        return [n.name for n in convs[: int(count)]]
    if kind == "last":
        trunk = [n for n in convs if n.name not in set(recurrent)]
        return [n.name for n in trunk[-int(count) :]]
    raise SystemExit(f"unknown group {group}")


def speed(path: str, feeds: list[dict[str, np.ndarray]], threads: int = 2) -> float:
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    session = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
    for feed in feeds[:3]:
        session.run(None, feed)
    start = time.perf_counter()
    for feed in feeds:
        session.run(None, feed)
    return 1000.0 * (time.perf_counter() - start) / len(feeds)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("model")
    parser.add_argument("--calibration", required=True)
    parser.add_argument("--eval-frames", required=True)
    parser.add_argument("--groups", nargs="+", default=["none", "depthwise", "first:8", "last:4"])
    parser.add_argument("--out", default="runs/probe/int8")
    args = parser.parse_args()
    metadata = get_metadata(onnx.load(args.model, load_external_data=False))
    size = (metadata.input_width, metadata.input_height, metadata.fit)
    calibration = parse_frame_spec(args.calibration, *size)
    evaluation = parse_frame_spec(args.eval_frames, *size, seed=1000)
    states = [s.input for s in metadata.states]
    feeds = [
        session_inputs(metadata, evaluation.frames[i : i + 1], zero_state(metadata, 1))
        for i in range(0, len(evaluation), max(1, len(evaluation) // 40))
    ]
    print(f"fp32 {speed(args.model, feeds):.1f} ms/frame (batch 1, 2 threads)", flush=True)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="int8-probe-") as work:
        prepared = os.path.join(work, "prepared.onnx")
        quant_pre_process(args.model, prepared, skip_symbolic_shape=True)
        proto = onnx.load(prepared)
        _name_nodes(proto)
        onnx.save_model(proto, prepared)
        reader = SequenceCalibrationReader(args.model, calibration)
        for group in args.groups:
            excluded = group_nodes(proto.graph, group, states)
            out = os.path.join(args.out, f"int8_{group.replace(':', '').replace('+', '_')}.onnx")
            reader.rewind()
            quantize_static(
                prepared,
                out,
                reader,
                quant_format=QuantFormat.QDQ,
                activation_type=QuantType.QUInt8,
                weight_type=QuantType.QInt8,
                per_channel=True,
                calibrate_method=CalibrationMethod.MinMax,
                nodes_to_exclude=excluded,
            )
            # the int8 file keeps the fp32 file's metadata (compare_precision reads the input size)
            quantized = onnx.load(out)
            del quantized.metadata_props[:]
            quantized.metadata_props.extend(onnx.load(args.model).metadata_props)
            onnx.save_model(quantized, out)
            c = compare_precision(args.model, out, evaluation)
            print(
                f"{group}: {len(excluded)} nodes fp32, calibrated on {len(reader)} frames; on "
                f"{c.frames} frames AUC {c.auc_fp32:.2f} -> {c.auc_int8:.2f} "
                f"({c.auc_int8 - c.auc_fp32:+.2f} points), mean L_e vs fp32 {c.mean_le:.4f}; "
                f"{speed(out, feeds):.1f} ms/frame",
                flush=True,
            )


if __name__ == "__main__":
    main()
