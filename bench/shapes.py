"""Content-shaped input against the 448x224 letterbox: engine speed at each shape, side by side.

Usage (from the repository root; about a minute on 2 shared cores)::

    .venv/bin/python bench/shapes.py [--model runs/content_shape/default_content.onnx] \\
        [--reference models/default.onnx] [--shapes 448x128 384x128 320x96 448x256] \\
        [--threads 0] [--repeats 15] [--json runs/bench_shapes/shapes.json]

``--model`` is a content-shaped export (``horizon export --content-shaped``); without one, the
``tchl_effnet`` preset with random weights is exported content-shaped under ``runs/bench_shapes/``
(speed does not depend on the weights). At batch 1 and batch 8, one onnxruntime step with the
state fed back is timed at every content shape and at the 448x224 letterbox, twice: the fixed-shape
``--reference`` file (what is served today) and the content-shaped graph itself run at 448x224.
All cases of a batch take turns (:func:`model_export.speed.interleaved_ms_per_frame`), so a
shared machine's load hits them alike; the best of the repeats is kept and only the ratios
``letterbox ms / content ms`` (> 1: the content shape is faster) are meant to be read.

Which frame gets which shape: the default rule (target width 448, stride 32) gives KITTI's
1242x375 448x128, 16:9 448x256, 4:3 448x352; 320x96 is KITTI at target width 320 and 384x128 KITTI
at 384 (the smaller targets the accuracy campaign would have to qualify).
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

from horizon.imaging import InputShape  # noqa: E402
from model_export.onnx_export import read_input_shape, read_metadata  # noqa: E402
from model_export.speed import OnnxStepper, interleaved_ms_per_frame  # noqa: E402

DEFAULT_SHAPES = ("448x128", "384x128", "320x96", "448x256")
LETTERBOX = (448, 224)
BATCHES = (1, 8)


def untrained_content_model(folder: Path) -> Path:
    """``tchl_effnet`` (random weights) exported content-shaped, once, under ``folder``."""
    path = folder / "tchl_effnet_content.onnx"
    if path.is_file():
        return path
    from horizon.models import create_model
    from model_export.onnx_export import export_step_onnx

    model = create_model("tchl_effnet", init="random").eval()
    print(f"exporting {path} (untrained tchl_effnet, content-shaped) ...", flush=True)
    return export_step_onnx(model, path, input_shape=InputShape("width", 448))


def parse_shape(text: str) -> tuple[int, int]:
    width, _, height = text.partition("x")
    return int(width), int(height)


def measure(
    model: Path,
    reference: Path | None,
    shapes: list[tuple[int, int]],
    threads: int | None,
    repeats: int,
) -> dict[str, Any]:
    """Best ms per frame of every case at each batch, and each content shape's speed-up."""
    rule = read_input_shape(model)
    if rule is None:
        raise SystemExit(f"{model} is not content-shaped; export it with --content-shaped")
    for width, height in [*shapes, LETTERBOX]:
        if not rule.accepts(width, height):
            raise SystemExit(f"{model} does not accept {width}x{height} (its rule: {rule})")
    results: dict[str, Any] = {}
    for batch in BATCHES:
        cases: dict[str, OnnxStepper] = {}
        if reference is not None:
            cases["letterbox 448x224 (fixed file)"] = OnnxStepper(reference, batch, threads)
        cases["letterbox 448x224 (content graph)"] = OnnxStepper(model, batch, threads, LETTERBOX)
        for width, height in shapes:
            cases[f"{width}x{height}"] = OnnxStepper(model, batch, threads, (width, height))
        ms = dict(zip(cases, interleaved_ms_per_frame(list(cases.values()), repeats), strict=True))
        fixed = ms.get("letterbox 448x224 (fixed file)")
        same_graph = ms["letterbox 448x224 (content graph)"]
        rows = {}
        for name, value in ms.items():
            rows[name] = {
                "ms_per_frame_best": value,
                "x_vs_content_graph_letterbox": same_graph / value,
                "x_vs_fixed_letterbox": fixed / value if fixed else None,
                "input_pixels": cases[name].size[0] * cases[name].size[1],
            }
        results[f"batch{batch}"] = rows
    return results


def table(results: dict[str, Any]) -> str:
    lines = [
        "| shape | batch | pixels vs 448x224 | x vs fixed letterbox | x vs content graph at 448x224 |"
    ]
    lines.append("|---|---|---|---|---|")
    for batch_key, rows in results.items():
        for name, row in rows.items():
            fixed = row["x_vs_fixed_letterbox"]
            lines.append(
                f"| {name} | {batch_key.removeprefix('batch')} | "
                f"{row['input_pixels'] / (448 * 224):.2f} | "
                f"{'' if fixed is None else f'{fixed:.2f}'} | "
                f"{row['x_vs_content_graph_letterbox']:.2f} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, help="a content-shaped .onnx (default: untrained)")
    parser.add_argument(
        "--reference",
        type=Path,
        default=REPO / "models" / "default.onnx",
        help="the fixed 448x224 letterbox file to compare with (skipped when absent)",
    )
    parser.add_argument("--shapes", nargs="+", default=list(DEFAULT_SHAPES), help="WxH ...")
    parser.add_argument("--threads", type=int, default=0, help="onnxruntime threads (0: default)")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    model = args.model or untrained_content_model(REPO / "runs" / "bench_shapes")
    reference = args.reference if args.reference and args.reference.is_file() else None
    if reference is not None:
        meta = read_metadata(reference)
        if (meta.input_width, meta.input_height) != LETTERBOX:
            raise SystemExit(f"{reference} is {meta.input_width}x{meta.input_height}, not 448x224")
    shapes = [parse_shape(s) for s in args.shapes]
    results = {
        "when": time.strftime("%Y-%m-%d %H:%M"),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, load {os.getloadavg()}",
        "model": str(model),
        "reference": str(reference) if reference else None,
        "threads": args.threads,
        "repeats": args.repeats,
        "cases": measure(model, reference, shapes, args.threads or None, args.repeats),
    }
    print(f"{model} vs {reference or 'its own graph'} at 448x224; {results['machine']}")
    print(table(results["cases"]))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1) + "\n")
    return results


if __name__ == "__main__":
    main()
