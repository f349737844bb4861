"""Exported models side by side: onnxruntime ms per frame at batch 1 and 8, and the speed-up of
each over the first, timed in turn in one run (a shared, noisy machine: read the ratios).

Usage (from the repository root)::

    .venv/bin/python bench/onnx_speed.py models/default.onnx runs/fast/f2/fast.onnx \\
        [--threads 2] [--repeats 20] [--batches 1 8] [--json runs/onnx_speed.json]

Each file runs at its metadata's input size with its state fed back
(:class:`model_export.speed.OnnxStepper`), best of ``--repeats`` interleaved steps
(:func:`model_export.speed.interleaved_ms_per_frame`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run as a script: make the checkout importable
    sys.path.insert(0, str(REPO))


def main(argv: list[str] | None = None) -> int:
    from model_export.speed import OnnxStepper, interleaved_ms_per_frame

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", help="ONNX files; the first is the reference")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    rows = []
    for batch in args.batches:
        steppers = [OnnxStepper(m, batch, threads=args.threads) for m in args.models]
        times = interleaved_ms_per_frame(steppers, repeats=args.repeats)
        for model, stepper, ms in zip(args.models, steppers, times, strict=True):
            rows.append(
                {
                    "model": model,
                    "input": "x".join(map(str, stepper.size)),
                    "batch": batch,
                    "ms_per_frame": round(ms, 2),
                    "speedup": round(times[0] / ms, 2),
                }
            )
    print(
        f"threads {args.threads}, best of {args.repeats}, load {os.getloadavg()[0]:.1f}, "
        f"{time.strftime('%Y-%m-%d %H:%M')}"
    )
    print("| model | input | batch | ms/frame | x first |\n|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['model']} | {r['input']} | {r['batch']} | {r['ms_per_frame']} | {r['speedup']} |"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
