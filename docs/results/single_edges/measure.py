"""One image at a time, as ``POST /v1/horizon`` answers it, with and without the edges' turn.

    python docs/results/single_edges/measure.py --model models/default.onnx --data FOLDER [...]

Each labelled frame goes through the service's own path for one image (:func:`service.stream.
process_frame` on a fresh stream: the model from a zero state, the service's default intrinsics),
and its line is then turned about the principal point until the frame's near-vertical edges agree
with it (:func:`horizon.edges.refine` on the frame's segments, found in its grey image as a stream
with ``calibration.edges`` finds them). Prints, per folder, the AUC of both, the frames the edges
turned, and the border bias (x 10^-3 of the height).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from horizon.data.datasets import load_rgb
from horizon.data.labels import find_sequences, read_labels
from horizon.edges import find_segments, refine
from horizon.geometry import Horizon, max_horizon_error
from horizon.metrics import horizon_auc
from service.engine import Engine
from service.stream import StreamState, process_frame


def bias(estimates: list[Horizon], truths: list[Horizon]) -> str:
    left = np.mean(
        [(e.y_left - t.y_left) / t.height for e, t in zip(estimates, truths, strict=True)]
    )
    right = np.mean(
        [(e.y_right - t.y_right) / t.height for e, t in zip(estimates, truths, strict=True)]
    )
    return f"{1000 * left:+.0f} / {1000 * right:+.0f}"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True)
    parser.add_argument("--data", nargs="+", type=Path, required=True)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    engine = Engine(args.model, intra_op_threads=args.threads)
    print(f"{args.model}:")
    print("| set | frames | turned | AUC | AUC, turned by the edges | bias | bias, turned |")
    print("|---|---|---|---|---|---|---|")
    for folder in args.data:
        raw: list[Horizon] = []
        turned: list[Horizon] = []
        truths: list[Horizon] = []
        used = 0
        for sequence in find_sequences(folder):
            for label in read_labels(sequence):
                rgb = load_rgb(sequence / label.image)
                stream = StreamState.for_engine(engine, "rest", "", smoothing=1.0)
                estimate = process_frame(engine, stream, rgb)
                turn = refine(estimate.raw, estimate.intrinsics, find_segments(rgb))
                used += turn.segments > 0
                raw.append(estimate.raw)
                turned.append(turn.horizon)
                truths.append(label.horizon)
        auc = [
            100 * horizon_auc([max_horizon_error(e, t) for e, t in zip(lines, truths, strict=True)])
            for lines in (raw, turned)
        ]
        print(
            f"| {folder} | {len(truths)} | {used} | {auc[0]:.2f} | {auc[1]:.2f} "
            f"| {bias(raw, truths)} | {bias(turned, truths)} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
