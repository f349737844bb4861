"""How sure is a difference of two files' AUC on one set? A paired bootstrap over its frames.

    python docs/results/fast/paired.py runs/fast/eval/f6 runs/fast/eval/default SET [SET ...]

Reads ``A/SET/per_frame.csv`` and ``B/SET/per_frame.csv`` (``horizon evaluate``'s rows of the
same frames) and resamples the set's frame indices with replacement, 2,000 times (seed 0, per
set), in runs of ``--block`` consecutive frames (10, a second at 10 Hz, wrapping past the last
frame: a served answer carries its state from frame to frame, so neighbours are not independent
draws). A re-mounted set's copies share their frame indices (one draw takes frame i of every
copy), so a frame that is hard in every copy counts as one frame, not six. Prints the difference
of ``A - B`` in AUC points for the served row (``model_calibrated_motion``; ``--row`` for another)
with its 90 % interval and the share of draws under -1 (issue 31's one-point rule).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from horizon.metrics import horizon_auc


def errors(path: Path, row: str) -> tuple[np.ndarray, list[str]]:
    """``(copies, frame indices)`` errors of ``row`` (NaN where a copy lacks a frame)."""
    with path.open() as f:
        rows = list(csv.DictReader(f))
    copies = sorted({r["sequence"] for r in rows})
    frames = {f: j for j, f in enumerate(sorted({int(r["frame"]) for r in rows}))}
    where = {c: i for i, c in enumerate(copies)}
    table = np.full((len(copies), len(frames)), np.nan)
    for r in rows:
        table[where[r["sequence"]], frames[int(r["frame"])]] = float(r[f"{row}_error"])
    return table, copies


def auc_points(table: np.ndarray, columns: np.ndarray) -> float:
    values = table[:, columns].ravel()
    return 100.0 * horizon_auc(values[~np.isnan(values)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path)
    parser.add_argument("b", type=Path)
    parser.add_argument("sets", nargs="+")
    parser.add_argument("--row", default="model_calibrated_motion")
    parser.add_argument("--draws", type=int, default=2000)
    parser.add_argument("--block", type=int, default=10)
    args = parser.parse_args()
    for name in args.sets:
        rng = np.random.default_rng(0)  # each set its own draws, whatever the order of the sets
        a, copies = errors(args.a / name / "per_frame.csv", args.row)
        b, other = errors(args.b / name / "per_frame.csv", args.row)
        if copies != other or a.shape != b.shape:
            raise SystemExit(f"{name}: the two folders hold different frames")
        n = a.shape[1]
        every = np.arange(n)
        diff = auc_points(a, every) - auc_points(b, every)
        blocks = -(-n // args.block)
        starts = rng.integers(0, n, (args.draws, blocks))
        columns = (starts[:, :, None] + np.arange(args.block)).reshape(args.draws, -1)[:, :n] % n
        draws = np.array([auc_points(a, c) - auc_points(b, c) for c in columns])
        low, high = np.percentile(draws, [5, 95])
        print(
            f"{name}: {len(copies)} x {n} frames, {diff:+.2f} [{low:+.2f}, {high:+.2f}], "
            f"P(< -1) {np.mean(draws < -1):.2f}"
        )


if __name__ == "__main__":
    main()
