"""How much of a large roll each method recovers, by frame index within its sequence.

Reads ``horizon evaluate``'s ``per_frame.csv`` (one row per frame, each method's line by its
heights at the borders) and prints, per method and per band of frame indices, the mean ratio of the
predicted to the true line slope on frames whose true line is tilted by at least ``--min-deg``
(1.0: the whole roll; 0: a level line), and the mean ``L_e`` over every frame of the band. Frame
index goes with content (every mount of a re-mounted set shares its frames), so a fall is the
recurrent state's only where the same network run with its state reset, or the twin, does not
share it::

    .venv/bin/python docs/results/roll_drift.py docs/results/odometry04_remount [--methods model single]
"""

from __future__ import annotations

import argparse
import csv
import math
from dataclasses import dataclass
from pathlib import Path

BANDS = ((0, 4), (4, 8), (8, 16), (16, 32), (32, None))


@dataclass(frozen=True)
class Band:
    start: int
    stop: int | None
    tilted: int  # frames with a true tilt >= min_deg
    roll_ratio: float | None  # mean predicted / true slope over them
    frames: int
    mean_le: float | None

    @property
    def name(self) -> str:
        return f"{self.start}-{self.stop - 1}" if self.stop is not None else f"{self.start}+"


def _slope(row: dict[str, str], prefix: str) -> float:
    return float(row[f"{prefix}_y_right"]) - float(row[f"{prefix}_y_left"])


def drift(
    rows: list[dict[str, str]], method: str, width: float, min_deg: float = 4.0
) -> list[Band]:
    """The bands of :data:`BANDS` for ``method`` (a column prefix of ``per_frame.csv``)."""
    limit = width * math.tan(math.radians(min_deg))
    out = []
    for start, stop in BANDS:
        rows_in = [
            r for r in rows if int(r["frame"]) >= start and (stop is None or int(r["frame"]) < stop)
        ]
        tilted = [r for r in rows_in if abs(_slope(r, "true")) >= limit]
        ratio = (
            sum(_slope(r, method) / _slope(r, "true") for r in tilted) / len(tilted)
            if tilted
            else None
        )
        errors = [float(r[f"{method}_error"]) for r in rows_in]
        mean_le = sum(errors) / len(errors) if errors else None
        out.append(Band(start, stop, len(tilted), ratio, len(rows_in), mean_le))
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", nargs="+", type=Path, help="horizon evaluate output folders")
    parser.add_argument("--methods", nargs="+", default=["model", "single"])
    parser.add_argument("--width", type=float, default=625.0, help="image width (paper format)")
    parser.add_argument("--min-deg", type=float, default=4.0, help="true tilt to count a frame")
    args = parser.parse_args(argv)
    for folder in args.folders:
        with (folder / "per_frame.csv").open(newline="") as f:
            rows = list(csv.DictReader(f))
        print(
            f"{folder}: roll recovered (predicted / true slope, frames tilted >= "
            f"{args.min_deg:g} deg) and mean L_e, by frame index"
        )
        for method in args.methods:
            cells = []
            for band in drift(rows, method, args.width, args.min_deg):
                ratio = "-" if band.roll_ratio is None else f"{band.roll_ratio:.2f}"
                le = "-" if band.mean_le is None else f"{band.mean_le:.3f}"
                cells.append(f"{band.name}: {ratio} / {le}")
            print(f"  {method:16s} " + "   ".join(cells))


if __name__ == "__main__":
    main()
