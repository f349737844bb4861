"""Probe: which part of the trunk costs int8 its accuracy? Quantise all of an exported step except a
chosen group of nodes, then compare with fp32 on labelled validation frames (as `horizon export
--int8` qualifies a copy: AUC change and mean L_e between the two).

Groups: ``none`` (scope "all"), ``depthwise`` (every grouped Conv), ``first:N`` (the first N Convs:
the stem and early blocks), ``last:N`` (the last N Convs before the first state-consuming node: the
trunk's end and the reduction), ``convs:A-B`` (Convs A to B-1 in graph order), ``recurrent`` (what
scope "backbone" keeps); ``A+B`` is the union of two groups. Files are timed interleaved at the end.

Usage: python docs/results/probes/int8_exclude.py MODEL.onnx --calibration SPEC --eval-frames SPEC
    --groups none depthwise first:8 last:4 [--out runs/probe/int8]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import onnx

from model_export.frames import parse_frame_spec
from model_export.onnx_export import get_metadata
from model_export.quantize import compare_precision, first_convs, quantize_int8, recurrent_nodes
from model_export.speed import OnnxStepper, interleaved_ms_per_frame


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
        return first_convs(graph, int(count))
    if kind == "last":
        trunk = [n for n in convs if n.name not in set(recurrent)]
        return [n.name for n in trunk[-int(count) :]]
    raise SystemExit(f"unknown group {group}")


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
    Path(args.out).mkdir(parents=True, exist_ok=True)
    paths = []
    for group in args.groups:
        out = os.path.join(args.out, f"int8_{group.replace(':', '').replace('+', '_')}.onnx")
        info = quantize_int8(
            args.model,
            out,
            calibration,
            scope="all",
            keep_fp32=lambda graph, group=group: group_nodes(graph, group, states),
        )
        c = compare_precision(args.model, out, evaluation)
        assert c.auc_fp32 is not None and c.auc_int8 is not None, "the frames need labels"
        print(
            f"{group}: {info.excluded_nodes} nodes fp32, calibrated on {info.calibration_frames} "
            f"frames; on {c.frames} frames AUC {c.auc_fp32:.2f} -> {c.auc_int8:.2f} "
            f"({c.auc_int8 - c.auc_fp32:+.2f} points), mean L_e vs fp32 {c.mean_le:.4f}",
            flush=True,
        )
        paths.append(out)
    for batch in (1, 8):  # every file timed in turn, so the machine's load hits them alike
        fp32_ms, *int8_ms = interleaved_ms_per_frame(
            [OnnxStepper(p, batch, 2) for p in [args.model, *paths]]
        )
        for group, ms in zip(args.groups, int8_ms, strict=True):
            print(
                f"batch {batch}: fp32 {fp32_ms:.1f} ms/frame, {group} {ms:.1f} (x{fp32_ms / ms:.2f})"
            )


if __name__ == "__main__":
    main()
