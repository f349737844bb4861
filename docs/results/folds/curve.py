"""A fold run's learning curve: its fold score at every epoch, against steps and CPU-hours.

    python docs/results/folds/curve.py runs/folds/fa_r4 [runs/folds/fb_r4 ...] [--threads 1]

Reads ``RUN/epochs.csv`` (written by ``horizon train``: per epoch the global step, the elapsed
seconds and ``val_auc_by_set``, the AUC of each ``--val`` set). A fold run validates on its fold's
four sets, so the epoch's fold score is the worst of them (the protocol's score, ``README.md``
here); only the last epoch's is the run's score, the others are the curve. CPU-hours are the
elapsed hours times the run's torch threads.
"""

from __future__ import annotations

import argparse
import csv
import json
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Point:
    epoch: int
    step: int
    cpu_hours: float
    by_set: dict[str, float]  # set name -> AUC %

    @property
    def fold_score(self) -> float:
        return min(self.by_set.values())


def read_curve(run: Path, threads: int = 1) -> list[Point]:
    """The run's points, one per epoch in ``epochs.csv``."""
    points = []
    with (run / "epochs.csv").open(newline="") as handle:
        for row in csv.DictReader(handle):
            by_set = json.loads(row["val_auc_by_set"] or "{}")
            if not by_set:
                raise ValueError(f"{run}: epoch {row['epoch']} has no per-set validation AUC")
            points.append(
                Point(
                    epoch=int(row["epoch"]),
                    step=int(row["global_step"]),
                    cpu_hours=float(row["elapsed_s"]) * threads / 3600.0,
                    by_set={Path(k).name: 100.0 * float(v) for k, v in by_set.items()},
                )
            )
    return points


def table(run: Path, points: list[Point]) -> str:
    names = list(points[0].by_set)
    lines = [
        f"### {run.name}",
        "",
        "| epoch | step | CPU-hours | " + " | ".join(names) + " | fold score |",
        "|---" * (len(names) + 4) + "|",
    ]
    for p in points:
        cells = " | ".join(f"{p.by_set[n]:.2f}" for n in names)
        lines.append(f"| {p.epoch} | {p.step} | {p.cpu_hours:.2f} | {cells} | {p.fold_score:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--threads", type=int, default=1, help="the runs' torch threads")
    args = parser.parse_args(argv)
    for run in args.runs:
        print(table(run, read_curve(run, args.threads)) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
