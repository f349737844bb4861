"""A run's logs: ``train.log`` (and stderr), ``steps.csv``, ``epochs.csv`` and ``loss.png``."""

from __future__ import annotations

import csv
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

STEP_FIELDS = ["global_step", "epoch", "loss", "lr", "loss_weight", "data_s", "compute_s"]
EPOCH_FIELDS = [
    "epoch",
    "global_step",
    "train_loss",
    "lr",
    "val_auc",
    "val_mean_error",
    "val_auc_by_set",
    "data_s",
    "compute_s",
    "data_fraction",
    "samples",
    "samples_per_s",
    "frames_per_s",
    "elapsed_s",
]


class RunLog:
    """Appends to the log files of the run folder ``out``."""

    def __init__(self, out: Path) -> None:
        self.out = out

    def message(self, text: str) -> None:
        """A timestamped line on stderr and in ``train.log``."""
        line = f"[{time.strftime('%H:%M:%S')}] {text}"
        print(line, file=sys.stderr, flush=True)
        with (self.out / "train.log").open("a") as fh:
            fh.write(line + "\n")

    def start_fresh(self) -> None:
        """Drop the CSVs of an earlier run in the same folder (a new, not resumed, run)."""
        for name in ("steps.csv", "epochs.csv"):
            (self.out / name).unlink(missing_ok=True)

    def resume_at(self, global_step: int) -> int:
        """Drop CSV rows past ``global_step``, the step of the checkpoint a run resumes from: a
        killed run logged steps after its last checkpoint, and the resumed run redoes them.
        Returns how many rows were dropped."""
        dropped = 0
        for name in ("steps.csv", "epochs.csv"):
            path = self.out / name
            if not path.is_file():
                continue
            with path.open(newline="") as fh:
                reader = csv.DictReader(fh)
                fields = list(reader.fieldnames or [])
                rows = list(reader)
            kept = [
                r
                for r in rows
                if not finite(r.get("global_step")) or float(r["global_step"]) <= global_step
            ]
            if len(kept) == len(rows):
                continue
            dropped += len(rows) - len(kept)
            tmp = path.with_suffix(".csv.tmp")
            with tmp.open("w", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=fields)
                writer.writeheader()
                writer.writerows(kept)
            tmp.replace(path)
        return dropped

    def append(self, name: str, fields: Sequence[str], row: dict[str, Any]) -> None:
        """One CSV row (the header first when the file is new)."""
        path = self.out / name
        new = not path.exists()
        with path.open("a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(fields))
            if new:
                writer.writeheader()
            writer.writerow({k: row.get(k, "") for k in fields})

    def step(self, row: dict[str, Any]) -> None:
        self.append("steps.csv", STEP_FIELDS, row)

    def epoch(self, row: dict[str, Any]) -> None:
        self.append("epochs.csv", EPOCH_FIELDS, row)

    def plot(self, history: Sequence[dict[str, Any]], title: str) -> None:
        """``loss.png``: the step losses and 1 - validation score per epoch."""
        from horizon.plots import plot_loss_curve

        steps, losses = [], []
        with (self.out / "steps.csv").open() as fh:
            for row in csv.DictReader(fh):
                steps.append(float(row["global_step"]))
                losses.append(float(row["loss"]))
        val = [(h["global_step"], 1.0 - h["val_auc"]) for h in history if finite(h["val_auc"])]
        plot_loss_curve(
            steps,
            losses,
            self.out / "loss.png",
            val_steps=[v[0] for v in val],
            val_losses=[v[1] for v in val],
            title=title,
        )


def finite(value: Any) -> bool:
    """Whether ``value`` is a finite number (CSV cells may be empty strings)."""
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False
