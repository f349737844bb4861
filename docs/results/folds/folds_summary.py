"""Issue 30's fold tables from ``horizon evaluate`` outputs (protocol: ``README.md`` here).

    python docs/results/folds/folds_summary.py docs/results/folds/eval_r2 > summary_r2.md

Reads ``EVAL/{a,b}/{set}/metrics.json``. A row's fold score is its worst AUC over the fold's sets;
a recipe's score is its worse fold; the best recipe score wins (ties within 0.5 points are the
protocol's to break, by input cost, and are flagged here). Bias is the mean signed error of the
line at the left and right borders (estimate minus truth, in units of image height, x 10^-3).
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path

FOLDS = {"a": "2011_09_30 held out", "b": "2011_09_26 held out"}
SETS = ("val_video", "val_video_remount", "val_stills", "val_stills_remount")
REFERENCES = ("training_mean", "mount_prior", "vp", "single", "compare:default")
NAMES = {
    "training_mean": "training mean",
    "mount_prior": "mount prior",
    "vp": "vanishing points",
    "single": "served twin",
    "compare:default": "served default",
}
# the recipe's lines as the service's mount estimator answers them (horizon evaluate's rows):
# scored as variants of the recipe, since the service adds them to any model
SERVICE_ROWS = {
    "model_calibrated": " + calibration",
    "model_calibrated_edges": " + edges + calibration",
    "model_calibrated_motion": " + edges + motion + calibration",
}
TIE_POINTS = 0.5
REMOUNT_GAP_POINTS = 5.0


@dataclass(frozen=True)
class Score:
    auc: float  # percent
    bias_left: float  # x 10^-3 of the image height
    bias_right: float


def read_fold(folder: Path) -> dict[str, dict[str, Score]]:
    """``{set: {row: Score}}`` for one fold's folder; a recipe's row is named by the recipe, its
    calibrated rows by the recipe and what the service adds."""
    out: dict[str, dict[str, Score]] = {}
    for name in SETS:
        path = folder / name / "metrics.json"
        if not path.is_file():
            raise SystemExit(f"folds_summary: {path} is missing; run evaluate_folds.sh first")
        metrics = json.loads(path.read_text())
        rows: dict[str, Score] = {}
        model = metrics["labels"]["model"]
        for key, values in metrics["methods"].items():
            if key.endswith("_smoothed"):
                continue
            if key == "model":
                row = model
            elif key in SERVICE_ROWS:
                row = f"{model}{SERVICE_ROWS[key]}"
            elif key.startswith("compare:") and key not in NAMES:
                row = key[len("compare:") :]
            else:
                row = key
            rows[row] = Score(
                100.0 * values["auc_horizon"],
                1000.0 * values.get("bias_left", math.nan),
                1000.0 * values.get("bias_right", math.nan),
            )
        out[name] = rows
    return out


def recipes(folds: dict[str, dict[str, dict[str, Score]]]) -> list[str]:
    """The rows that are recipes (not references), in first-seen order."""
    seen: list[str] = []
    for sets in folds.values():
        for rows in sets.values():
            seen += [r for r in rows if r not in REFERENCES and r not in seen]
    return seen


def fold_score(sets: dict[str, dict[str, Score]], row: str) -> float:
    """A row's worst AUC over the fold's sets."""
    return min(rows[row].auc for rows in sets.values())


def recipe_score(folds: dict[str, dict[str, dict[str, Score]]], row: str) -> float:
    """A row's worse fold score."""
    return min(fold_score(sets, row) for sets in folds.values())


def must_show(folds: dict[str, dict[str, dict[str, Score]]], row: str) -> list[str]:
    """The issue's must-shows for ``row``: one line each, saying whether it holds."""
    lines = []
    for fold, sets in folds.items():
        for name, rows in sets.items():
            beaten = [NAMES[r] for r in REFERENCES if r in rows and rows[r].auc >= rows[row].auc]
            verdict = (
                "beats every reference" if not beaten else f"does not beat {', '.join(beaten)}"
            )
            lines.append(f"- fold {fold}, {name}: {rows[row].auc:.2f}, {verdict}")
        for kind in ("video", "stills"):
            recorded = sets[f"val_{kind}"][row].auc
            remounted = sets[f"val_{kind}_remount"][row].auc
            holds = recorded - remounted <= REMOUNT_GAP_POINTS
            lines.append(
                f"- fold {fold}, {kind}: re-mounted {remounted:.2f} vs as recorded {recorded:.2f} "
                f"({'within' if holds else 'not within'} {REMOUNT_GAP_POINTS:g} points)"
            )
    return lines


def render(folds: dict[str, dict[str, dict[str, Score]]]) -> str:
    rows = recipes(folds) + [
        r for r in REFERENCES if any(r in s for f in folds.values() for s in f.values())
    ]
    out = ["# Issue 30: fold scores (written by folds_summary.py)", ""]
    for fold, sets in folds.items():
        out += [f"## Fold {fold} ({FOLDS.get(fold, fold)}): AUC % (bias left / right, x 10^-3)", ""]
        out.append("| row | " + " | ".join(sets) + " | fold score |")
        out.append("|---" * (len(sets) + 2) + "|")
        for row in rows:
            cells = [
                f"{s[row].auc:.2f} ({s[row].bias_left:+.0f} / {s[row].bias_right:+.0f})"
                for s in sets.values()
            ]
            out.append(
                f"| {NAMES.get(row, row)} | "
                + " | ".join(cells)
                + f" | {fold_score(sets, row):.2f} |"
            )
        out.append("")
    scored = sorted(((recipe_score(folds, r), r) for r in recipes(folds)), reverse=True)
    out += ["## Recipe scores (worse fold)", ""]
    out += [f"- {r}: {s:.2f}" for s, r in scored]
    if scored:
        best_score, best = scored[0]
        tied = [r for s, r in scored[1:] if best_score - s <= TIE_POINTS]
        out.append(
            f"- best: **{best}**"
            + (f" (tied within {TIE_POINTS} with {', '.join(tied)})" if tied else "")
        )
        out += ["", f"## Must-show for {best}", "", *must_show(folds, best)]
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("eval_dir", type=Path, help="evaluate_folds.sh's output folder")
    args = parser.parse_args(argv)
    folds = {
        fold: read_fold(args.eval_dir / fold) for fold in FOLDS if (args.eval_dir / fold).is_dir()
    }
    if not folds:
        raise SystemExit(f"folds_summary: no fold folders (a/, b/) under {args.eval_dir}")
    print(render(folds), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
