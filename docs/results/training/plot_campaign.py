"""Learning curves of issue 15's campaign: validation AUC per set against training frames seen.

Reads ``runs/campaign/<run>/epochs.csv`` (written by ``horizon train``), copies each into
``docs/results/training/campaign_<run>_epochs.csv`` and draws ``campaign_learning_curve.png``: one
panel per validation set plus the selection score (their mean), a line per run, frames seen
(optimiser steps x frames per step) on the x axis and the CPU-hours of each point in the legend.

    .venv/bin/python docs/results/training/plot_campaign.py [RUN ...]
"""

from __future__ import annotations

import csv
import json
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RUNS = HERE.parents[2] / "runs" / "campaign"
FRAMES_PER_STEP = 16  # B = 2 clips x S = 8 frames (docs/results/train_campaign.sh)
SHORT = {
    "data_cache/odometry/paper/odometry_04_image_2": "odometry 04 as recorded",
    "data_cache/odometry04_remount_paper": "odometry 04 re-mounted",
    "data_cache/synth_val": "synthetic validation",
}


# Runs that start from the stage-1 weights get a point at 0 frames: the stage-1 model on the same
# three validation sets, measured by `horizon evaluate` (runs/eval_stage1/<set>/metrics.json; its
# "model" row is the stage-1 default, "single" the stage-1 twin).
STAGE1_EVALS = HERE.parents[2] / "runs" / "eval_stage1"
STAGE1_SETS = {
    "odometry 04 as recorded": "odometry_04_image_2",
    "odometry 04 re-mounted": "odometry04_remount_paper",
    "synthetic validation": "synth_val",
}
STAGE1_ROWS = {"default_s1": "model", "twin_s1": "single"}


def stage1_start(run: str) -> dict[str, float] | None:
    """The 0-frames point of a run initialised from stage 1, when its evaluations exist."""
    row = STAGE1_ROWS.get(run)
    if row is None:
        return None
    point: dict[str, float] = {"frames": 0.0, "hours": 0.0}
    for panel, folder in STAGE1_SETS.items():
        path = STAGE1_EVALS / folder / "metrics.json"
        if not path.is_file():
            return None
        point[panel] = float(json.loads(path.read_text())["methods"][row]["auc_horizon"])
    point["score"] = sum(point[p] for p in STAGE1_SETS) / len(STAGE1_SETS)
    return point


def read_run(path: Path) -> list[dict[str, float]]:
    rows = []
    with path.open() as fh:
        for row in csv.DictReader(fh):
            by_set = json.loads(row.get("val_auc_by_set") or "{}")
            rows.append(
                {
                    "frames": float(int(row["global_step"]) * FRAMES_PER_STEP),
                    "hours": float(row["elapsed_s"]) / 3600.0,
                    "score": float(row["val_auc"]),
                    **{SHORT.get(k, k): float(v) for k, v in by_set.items()},
                }
            )
    return rows


def main(argv: list[str]) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = argv or sorted(p.name for p in RUNS.iterdir() if (p / "epochs.csv").is_file())
    runs = {}
    for name in names:
        source = RUNS / name / "epochs.csv"
        shutil.copyfile(source, HERE / f"campaign_{name}_epochs.csv")
        start = stage1_start(name)
        runs[name] = ([start] if start else []) + read_run(source)
        if start:
            (HERE / f"campaign_{name}_start.json").write_text(json.dumps(start, indent=2) + "\n")
    panels = ["score", *SHORT.values()]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), sharey=True)
    for ax, panel in zip(axes, panels, strict=True):
        for name, rows in runs.items():
            points = [(r["frames"], 100 * float(r[panel])) for r in rows if panel in r]
            if not points:
                continue
            hours = float(rows[-1]["hours"])
            ax.plot(*zip(*points, strict=True), marker="o", ms=3, label=f"{name} ({hours:.1f} h)")
        ax.set_title("selection score (mean of the three)" if panel == "score" else panel)
        ax.set_xlabel("training frames seen")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("validation AUC (%)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "campaign_learning_curve.png", dpi=90)
    for name, rows in runs.items():
        best = max(rows, key=lambda r: r["score"])
        print(
            f"{name}: {len(rows)} epochs, best score {100 * float(best['score']):.2f} % at "
            f"{best['frames']} frames"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
