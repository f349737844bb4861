"""Learning curves of issue 15's campaign: validation AUC per set against training frames seen.

Reads ``runs/campaign/<run>/epochs.csv`` (written by ``horizon train``), copies each into
``docs/results/training/campaign_<run>_epochs.csv`` and draws the stage's figure
(``campaign_learning_curve.png`` for stage 3, ``campaign_s4_learning_curve.png`` for stage 4,
``campaign_s5_learning_curve.png`` for stages 5-10, which share their sets): one panel per
validation set plus the selection score (their mean), a line per run (dashed: its ``--ema``
files, scored by ``horizon validate`` into ``runs/campaign/<run>/scores_*.json``, copied beside
the CSVs), frames seen (optimiser steps x frames per step) on the x axis and the CPU-hours of
each point in the legend. A run whose folder is gone (a fresh checkout has no ``runs/``) is drawn
from the copies committed here. Stage 5's also gets ``campaign_s5_worst_set.png``: the worst real
validation set of each run's scored ``--ema`` files, the number its selection rules read.

    .venv/bin/python docs/results/training/plot_campaign.py [--stage s3|s4|s5] [RUN ...]

The figure holds only the runs named, so the stage-5 figures as committed are redrawn with every
run of stages 5-20, the defaults first:

    .venv/bin/python docs/results/training/plot_campaign.py --stage s5 default_s5 default_s5b \
        default_s6 default_s7 default_s8 default_s9 default_s10 default_s11 default_s12 \
        default_s13 default_s15 default_s15b default_s16 default_s17 default_s19 default_s20 \
        twin_s5 twin_s5b twin_s6 twin_s19
"""

from __future__ import annotations

import csv
import gzip
import json
import re
import shutil
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
RUNS = HERE.parents[2] / "runs" / "campaign"
FRAMES_PER_STEP = 16  # B = 2 clips x S = 8 frames (docs/results/train_campaign.sh)
# Validation sets: (the epochs.csv key, the panel's title); the stage-1 evaluations live in
# runs/<eval folder>/<the key's last part>/.
O04 = ("data_cache/odometry/paper/odometry_04_image_2", "odometry 04 as recorded")
O06 = ("data_cache/odometry/paper/odometry_06_image_0", "odometry 06 as recorded")
O04R = ("data_cache/odometry04_remount_paper", "odometry 04 re-mounted")
O06R = ("data_cache/odometry06_remount_paper", "odometry 06 re-mounted")
K13 = ("data_cache/kitti/paper/2011_09_26_drive_0013", "drive 0013 as recorded")
K13R = ("data_cache/kitti0013_remount_paper", "drive 0013 re-mounted")
SYNTH_VAL = ("data_cache/synth_val", "synthetic validation")
SETS = {
    "s3": [O04, O04R, SYNTH_VAL],
    "s4": [O04, O06, O04R, O06R, SYNTH_VAL],
    "s5": [K13, K13R, O04, O04R, SYNTH_VAL],
}
FIGURES = {
    "s3": "campaign_learning_curve.png",
    "s4": "campaign_s4_learning_curve.png",
    "s5": "campaign_s5_learning_curve.png",
}


# a stage's runs, by their folder names under runs/campaign/ (stage 4's end in _s4, stage 5's in
# _s5 or _s5b; stages 6 on in _s6, _s7, .. _s15, ...: drawn with stage 5, the same validation sets)
def stage_of(run: str) -> str:
    if re.search(r"_s(5b?|[6-9]|\d\d)$", run):
        return "s5"
    return "s4" if run.endswith("_s4") else "s3"


# B x S by stage (train_campaign.sh): 8 clips of 8 from stage 5b, 3 of 24 in stages 8-10 and
# 14-16 (the twin's stage-9 run twin_s6 has stage 6's 8 of 8; stage 11 8 of 8 again), else 2 of 8
STEP_FRAMES = {
    "_s5b": 64,
    "_s6": 64,
    "_s7": 64,
    "_s8": 72,
    "_s9": 72,
    "_s10": 72,
    "_s11": 64,
    "_s12": 64,
    "_s13": 64,
    "_s14": 72,
    "_s15": 72,
    "_s15b": 72,
    "_s16": 72,
    "_s17": 64,
    "_s19": 64,
    "_s20": 64,
}
# Runs that continue another run's pick: the frames that pick had seen (default_s8 and
# default_s9 fine-tune default_s6's EMA at epoch 5, 150 steps of 64 frames; default_s10 and
# default_s11 start from twin_s6's EMA at epoch 6, 180 steps of 64; default_s12 from
# default_s11's EMA at epoch 6, 180 more, and default_s13 too; default_s14 from default_s12's EMA
# at epoch 2, 60 more, and stages 15, 15b, 16, 17, 19 and 20 too; twin_s19 from twin_s6's EMA at epoch 6).
INIT_FRAMES = {
    "default_s8": 150 * 64,
    "default_s9": 150 * 64,
    "default_s10": 180 * 64,
    "default_s11": 180 * 64,
    "default_s12": 360 * 64,
    "default_s13": 360 * 64,
    "default_s14": 360 * 64 + 60 * 64,
    "default_s15": 360 * 64 + 60 * 64,
    "default_s15b": 360 * 64 + 60 * 64,
    "default_s16": 360 * 64 + 60 * 64,
    "default_s17": 360 * 64 + 60 * 64,
    "default_s19": 360 * 64 + 60 * 64,
    "default_s20": 360 * 64 + 60 * 64,
    "twin_s19": 180 * 64,
}


def frames_per_step(run: str) -> int:
    """B x S of a run, by its stage's suffix."""
    for suffix, frames in STEP_FRAMES.items():
        if run.endswith(suffix):
            return frames
    return FRAMES_PER_STEP


# Runs that start from the stage-1 weights get a point at 0 frames: the stage-1 model on the same
# validation sets, measured by `horizon evaluate` (runs/<folder>/<set>/metrics.json; its "model"
# row is the stage-1 default, "single" the stage-1 twin).
STAGE1_EVALS = {"s3": "eval_stage1", "s4": "eval_s4", "s5": "eval_s5"}
STAGE1_ROWS = {
    "default_s1": "model",
    "twin_s1": "single",
    "default_s4": "model",
    "twin_s4": "single",
    "default_s5": "model",
    "twin_s5": "single",
    "default_s5b": "model",
    "twin_s5b": "single",
    "default_s6": "model",
    "default_s7": "model",
    "twin_s6": "single",
}


def stage1_start(run: str, stage: str) -> dict[str, float] | None:
    """The 0-frames point of a run initialised from stage 1, when its evaluations exist."""
    row = STAGE1_ROWS.get(run)
    if row is None:
        return None
    point: dict[str, float] = {"frames": 0.0, "hours": 0.0}
    for key, panel in SETS[stage]:
        path = HERE.parents[2] / "runs" / STAGE1_EVALS[stage] / Path(key).name / "metrics.json"
        if not path.is_file():
            return None
        point[panel] = float(json.loads(path.read_text())["methods"][row]["auc_horizon"])
    point["score"] = sum(point[p] for _, p in SETS[stage]) / len(SETS[stage])
    return point


def read_run(path: Path, stage: str, run: str) -> list[dict[str, float]]:
    """``run``'s epochs.csv at ``path`` (its folder's or the committed copy)."""
    short = dict(SETS[stage])
    per_step = frames_per_step(run)
    start = INIT_FRAMES.get(run, 0)
    rows = []
    with path.open() as fh:
        for row in csv.DictReader(fh):
            by_set = json.loads(row.get("val_auc_by_set") or "{}")
            rows.append(
                {
                    "epoch": float(row["epoch"]),
                    "frames": float(start + int(row["global_step"]) * per_step),
                    "hours": float(row["elapsed_s"]) / 3600.0,
                    "score": float(row["val_auc"]),
                    **{short.get(k, k): float(v) for k, v in by_set.items()},
                }
            )
    return rows


def read_ema(name: str, stage: str, rows: list[dict[str, float]]) -> list[dict[str, float]]:
    """The ``--ema`` files' scores at the frames of their epochs (``rows``, from
    :func:`read_run`), for the dashed lines: ``horizon validate`` JSON from
    ``runs/campaign/<run>/scores_*.json``, copied to ``campaign_<run>_scores.json.gz`` here."""
    short = dict(SETS[stage])
    frames = {int(r["epoch"]): r["frames"] for r in rows if "epoch" in r}
    scored = [
        i for p in sorted((RUNS / name).glob("scores_*.json")) for i in json.loads(p.read_text())
    ]
    committed = HERE / f"campaign_{name}_scores.json.gz"
    if scored:
        committed.write_bytes(
            gzip.compress((json.dumps(scored, indent=1) + "\n").encode(), mtime=0)
        )
    elif committed.is_file():  # the run folder is gone: its scores as committed
        scored = json.loads(gzip.decompress(committed.read_bytes()))
    points = {}
    for item in scored:
        checkpoint = Path(item["checkpoint"]).name
        if not (checkpoint.startswith("epoch_") and checkpoint.endswith("_ema.pt")):
            continue
        if not all(key in item["auc_by_set"] for key in short):
            continue  # scored on other sets (stage 11's wider re-mounts): not this figure's
        epoch = int(checkpoint.split("_")[1])
        points[epoch] = {
            "frames": frames[epoch],
            "score": float(item["score"]),
            **{short.get(k, k): float(v) for k, v in item["auc_by_set"].items()},
        }
    return [points[e] for e in sorted(points)]


# the real validation sets of stage 5 on; the rule from stage 6 scores a file by its worst
REAL_S5 = [panel for key, panel in SETS["s5"] if key != SYNTH_VAL[0]]


# the stage-11 rule's real validation sets (the wider re-mounts), in the EMA files' scores
REAL_S11 = (
    "data_cache/kitti/paper/2011_09_26_drive_0013",
    "data_cache/kitti0013_remount8_paper",
    "data_cache/odometry/paper/odometry_04_image_2",
    "data_cache/odometry04_remount12_paper",
)


def worst_stage11(name: str, rows: list[dict[str, float]]) -> list[tuple[float, float]]:
    """(frames, worst stage-11 set AUC %) of ``name``'s EMA files scored on the wider re-mounts."""
    frames = {int(r["epoch"]): r["frames"] for r in rows if "epoch" in r}
    committed = HERE / f"campaign_{name}_scores.json.gz"
    scored = json.loads(gzip.decompress(committed.read_bytes())) if committed.is_file() else []
    points: dict[int, float] = {}
    for item in scored:
        checkpoint = Path(item["checkpoint"])
        if not (checkpoint.name.startswith("epoch_") and checkpoint.name.endswith("_ema.pt")):
            continue
        if f"/{name}/" not in f"/{checkpoint}" or not all(
            k in item["auc_by_set"] for k in REAL_S11
        ):
            continue
        epoch = int(checkpoint.name.split("_")[1])
        if epoch in frames:
            points[epoch] = 100 * min(float(item["auc_by_set"][k]) for k in REAL_S11)
    return [(frames[e], points[e]) for e in sorted(points)]


def worst_set_figure(
    plt: Any, runs: dict[str, list[dict[str, float]]], emas: dict[str, list[dict[str, float]]]
) -> None:
    """``campaign_s5_worst_set.png``: what the selection rules read, one line per run with scored
    ``--ema`` files, the worst real validation set against training frames seen: on the left the
    stage-6 and stage-9 rules' sets, on the right the stage-11 rule's (the wider re-mounts)."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(14, 4.6), sharey=True)
    colours = [plt.get_cmap("tab20")(i) for i in range(20)]
    for index, (name, points) in enumerate(emas.items()):
        hours = float(runs[name][-1]["hours"])
        style = "-" if name.startswith("default") else "--"
        label, colour = f"{name} ({hours:.1f} h)", colours[index % len(colours)]
        kept = [r for r in points if all(panel in r for panel in REAL_S5)]
        if kept:
            worst = [100 * min(float(r[panel]) for panel in REAL_S5) for r in kept]
            left.plot([r["frames"] for r in kept], worst, style, marker="o", ms=3, label=label,
                      color=colour)  # fmt: skip
        wider = worst_stage11(name, runs[name])
        if wider:
            right.plot(*zip(*wider, strict=True), style, marker="o", ms=3, label=label,
                       color=colour)  # fmt: skip
    left.set_title("worst of 0013 / 0013 x2 / 04 / 04 x6 (stages 6-10's rules)")
    right.set_title("worst of 0013 / 0013 x8 / 04 / 04 x12 (stage 11 on)")
    for ax in (left, right):
        ax.set_xlabel("training frames seen (from the stage-1 weights)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    left.set_ylabel("EMA files' AUC (%) (solid: temporal)")
    fig.tight_layout()
    fig.savefig(HERE / "campaign_s5_worst_set.png", dpi=90)
    plt.close(fig)


def main(argv: list[str]) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stage = "s3"
    if argv[:1] == ["--stage"]:
        stage, argv = argv[1], argv[2:]
    names = argv or sorted(
        p.name for p in RUNS.iterdir() if (p / "epochs.csv").is_file() and stage_of(p.name) == stage
    )
    runs = {}
    emas = {}
    for name in names:
        source, copy = RUNS / name / "epochs.csv", HERE / f"campaign_{name}_epochs.csv"
        if source.is_file():
            shutil.copyfile(source, copy)
        elif not copy.is_file():
            raise SystemExit(f"no {source} and no committed {copy.name}")
        start = stage1_start(name, stage)
        start_copy = HERE / f"campaign_{name}_start.json"
        if start:
            start_copy.write_text(json.dumps(start, indent=2) + "\n")
        elif start_copy.is_file():  # its evaluations are gone: the point as committed
            start = json.loads(start_copy.read_text())
        rows = read_run(copy, stage, name)
        emas[name] = read_ema(name, stage, rows)
        runs[name] = ([start] if start else []) + rows
    panels = ["score", *(panel for _, panel in SETS[stage])]
    # a grid of panels (three a row) over one legend below them: readable with twenty runs
    columns = 3
    rows_of_panels = -(-len(panels) // columns)
    fig, grid = plt.subplots(
        rows_of_panels, columns, figsize=(5.2 * columns, 3.6 * rows_of_panels + 2.4),
        sharey=True, squeeze=False,
    )  # fmt: skip
    axes = list(grid.flat)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    for ax, panel in zip(axes, panels, strict=False):
        ax.set_prop_cycle(color=[plt.get_cmap("tab20")(i) for i in range(20)])  # twenty runs
        for name, rows in runs.items():
            points = [(r["frames"], 100 * float(r[panel])) for r in rows if panel in r]
            if not points:
                continue
            hours = float(rows[-1]["hours"])
            line = ax.plot(
                *zip(*points, strict=True), marker="o", ms=3, label=f"{name} ({hours:.1f} h)"
            )
            ema = [(r["frames"], 100 * float(r[panel])) for r in emas[name] if panel in r]
            if ema:
                ax.plot(
                    *zip(*ema, strict=True),
                    ls="--",
                    marker="x",
                    ms=4,
                    color=line[0].get_color(),
                    label=f"{name}, weight EMA",
                )
        count = len(SETS[stage])
        ax.set_title(f"selection score (mean of the {count})" if panel == "score" else panel)
        ax.set_xlabel("training frames seen")
        ax.grid(alpha=0.3)
    for row in grid:
        row[0].set_ylabel("validation AUC (%)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 2.4 / (3.6 * rows_of_panels + 2.4), 1, 1))
    fig.savefig(HERE / FIGURES[stage], dpi=90)
    plt.close(fig)
    if stage == "s5":
        worst_set_figure(plt, runs, emas)
    for name, rows in runs.items():
        best = max(rows, key=lambda r: r["score"])
        print(
            f"{name}: {len(rows)} epochs, best score {100 * float(best['score']):.2f} % at "
            f"{best['frames']} frames"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
