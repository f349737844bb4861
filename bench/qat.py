"""A fully int8 trunk (QAT, QDQ export) against the fp32 export: int8 kernels, parity and speed.

Usage (from the repository root; a few minutes on 2 shared cores)::

    .venv/bin/python bench/qat.py [--checkpoint runs/qat/default_qat/ema.pt] \\
        [--reference models/default.onnx] [--calibration data_cache/kitti/original:64] \\
        [--threads 1] [--repeats 15] [--also models/default_int8.onnx] \
        [--out runs/bench_qat] [--json runs/bench_qat/qat.json]

Without ``--checkpoint`` the served weights are recovered from ``--reference``
(``python -m model_export.recover``), made quantisation-aware (BatchNorm folded, fake int8) and
calibrated on ``--calibration`` frames, *untrained*: its speed is that of a fine-tuned QAT model
(the graph is the same), its accuracy is not. The QDQ file is exported under ``--out``; the script
counts the convolutions onnxruntime runs as int8 (``QLinearConv``) and fp32, checks parity against
the torch fake-quant model, and times it against ``--reference`` at batch 1 and 8, interleaved
(:func:`model_export.speed.interleaved_ms_per_frame`; only the ratios are meant to be read), with
any ``--also`` files (e.g. the shipped post-training int8 copy) in the same rounds.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run as a script: make the checkout importable
    sys.path.insert(0, str(REPO))

BATCHES = (1, 8)


def qat_model(args: argparse.Namespace) -> tuple[Any, str]:
    """The QAT network to export and where its weights came from."""
    import numpy as np
    import torch

    from horizon.models import load_checkpoint, quantized
    from model_export.frames import parse_frame_spec

    if args.checkpoint:
        model, _ = load_checkpoint(args.checkpoint)
        return model, str(args.checkpoint)
    recovered = args.out / "recovered.pt"
    if not recovered.is_file():
        from model_export.recover import main as recover

        print(f"recovering the weights of {args.reference} into {recovered} ...", flush=True)
        recover([str(args.reference), "--out", str(recovered)])
    model, _ = load_checkpoint(recovered)
    model.quantize_trunk()
    config = model.config
    frames = parse_frame_spec(
        args.calibration, int(config.input_width), int(config.input_height), str(config.fit)
    ).frames
    batch = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float()
    with quantized.observing(model), torch.no_grad():
        for start in range(0, len(batch), 8):
            model(batch[start : start + 8].unsqueeze(1))
    quantized.freeze(model)
    return model, f"{args.reference} recovered, QAT-calibrated on {args.calibration}, untrained"


def _cpu() -> str:
    """The CPU model and whether it has VNNI (int8 dot products without int16 saturation)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor()
    name = next(
        (line.split(":", 1)[1].strip() for line in text.splitlines() if "model name" in line), ""
    )
    flags = next(
        (line.split(":", 1)[1].split() for line in text.splitlines() if line.startswith("flags")),
        [],
    )
    vnni = "VNNI" if {"avx512_vnni", "avx_vnni"} & set(flags) else "no VNNI"
    return f"{name} ({'AVX-512' if 'avx512f' in flags else 'AVX2' if 'avx2' in flags else 'no AVX2'}, {vnni})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", type=Path, help="a QAT checkpoint (horizon train --qat)")
    parser.add_argument("--reference", type=Path, default=REPO / "models" / "default.onnx")
    parser.add_argument("--calibration", default="data_cache/kitti/original:64")
    parser.add_argument("--parity-steps", type=int, default=16)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--also", type=Path, nargs="*", default=[], help="more files to time")
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "bench_qat")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)

    import onnxruntime as ort
    import torch

    from model_export.frames import default_frames
    from model_export.onnx_export import build_metadata
    from model_export.qat import check_qat_parity, export_qat_step, int8_kernels
    from model_export.speed import OnnxStepper, interleaved_ms_per_frame

    torch.set_num_threads(max(args.threads, 1))
    args.out.mkdir(parents=True, exist_ok=True)
    model, source = qat_model(args)
    path = args.out / "qat_int8.onnx"
    started = time.monotonic()
    export_qat_step(model, path, build_metadata(model))
    print(f"exported {path} in {time.monotonic() - started:.0f} s", flush=True)
    kernels = int8_kernels(path)
    print(f"onnxruntime kernels: {kernels.to_dict()}", flush=True)
    config = model.config
    frames = default_frames(
        args.parity_steps, int(config.input_width), int(config.input_height), str(config.fit)
    )
    parity = check_qat_parity(model, path, frames.frames[: args.parity_steps], threads=args.threads)
    print(parity.format(), flush=True)
    speed: dict[str, dict[str, float]] = {}
    for batch in BATCHES:
        files = [args.reference, path, *args.also]
        steppers = [OnnxStepper(f, batch, args.threads) for f in files]
        fp32_ms, int8_ms, *also_ms = interleaved_ms_per_frame(steppers, repeats=args.repeats)
        row = {"fp32_ms": fp32_ms, "int8_ms": int8_ms, "speedup": fp32_ms / int8_ms}
        for other, ms in zip(args.also, also_ms, strict=True):
            row[f"{other.name}_ms"] = ms
            row[f"{other.name}_speedup"] = fp32_ms / ms
        speed[f"batch{batch}"] = row
        others = "".join(
            f", {o.name} {ms:.1f} (x{fp32_ms / ms:.2f})"
            for o, ms in zip(args.also, also_ms, strict=True)
        )
        print(
            f"batch {batch}: fp32 {fp32_ms:.1f} ms/frame, QAT int8 {int8_ms:.1f} "
            f"(x{fp32_ms / int8_ms:.2f}){others}",
            flush=True,
        )
    document = {
        "measured": time.strftime("%Y-%m-%d %H:%M"),
        "machine": f"{platform.machine()} {_cpu()}, {os.cpu_count()} CPUs, "
        f"load {os.getloadavg()[0]:.1f}",
        "onnxruntime": ort.__version__,
        "torch": torch.__version__,
        "threads": args.threads,
        "repeats": args.repeats,
        "weights": source,
        "reference": str(args.reference),
        "int8": str(path),
        "kernels": kernels.to_dict(),
        "parity": {**parity.to_dict(), "frames": frames.sources, "reference": "torch fake-quant"},
        "speed": speed,
    }
    target = args.json or args.out / "qat.json"
    target.write_text(json.dumps(document, indent=2) + "\n")
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
