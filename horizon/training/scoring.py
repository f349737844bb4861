"""``horizon validate``: score checkpoints exactly as ``horizon train`` validates its epochs.

The campaign's selection rule (docs/results/campaign.md) compares candidates that no training run
validated itself: weight averages, ``--ema`` files, other runs' checkpoints. This verb gives each
the number a run writes to ``epochs.csv`` (up to float rounding): the AUC per ``--val`` spec
(:func:`horizon.training.validation.validate`) and their mean, the score.

    horizon validate runs/x/epochs/*.pt [--val data_cache/synth_val ...] --json scores.json

Without ``--val``, each checkpoint is scored on the validation sets its own run used.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def score_checkpoints(
    paths: list[Path], specs: list[str] | None = None, threads: int = 0, per_frame: bool = False
) -> list[dict[str, Any]]:
    """``[{"checkpoint", "score", "auc_by_set", "mean_error"}]`` for each path, in order, on
    ``specs`` or (``None``) on the ``--val`` sets of the run that saved each checkpoint; with
    ``per_frame``, each row also has ``"errors"``: ``{set: {sequence: [L_e per frame]}}``.

    Raises:
        ValueError: ``specs`` is ``None`` and a checkpoint records no validation sets.
    """
    import numpy as np
    import torch

    from horizon.memory import keep_freed_memory
    from horizon.models import load_checkpoint
    from horizon.training.validation import content_rule, validate

    keep_freed_memory()
    if threads:
        torch.set_num_threads(threads)
    rows = []
    for path in paths:
        model, extra = load_checkpoint(path, map_location="cpu")
        sets = specs if specs is not None else extra.get("args", {}).get("val")
        if not sets:
            raise ValueError(f"{path} records no validation sets; give --val")
        errors: dict[str, dict[str, list[float]]] = {}
        by_set, mean_error = validate(
            model,
            sets,
            torch.device("cpu"),
            errors_out=errors if per_frame else None,
            input_shape=content_rule(extra.get("args", {}).get("content_shape")),
        )
        row: dict[str, Any] = {
            "checkpoint": str(path),
            "score": float(np.mean(list(by_set.values()))) if by_set else float("nan"),
            "auc_by_set": by_set,
            "mean_error": mean_error,
        }
        if per_frame:
            row["errors"] = errors
        rows.append(row)
    return rows


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="horizon validate",
        description="Score checkpoints as 'horizon train' scores its epochs: the mean over the "
        "--val specs of each one's AUC.",
    )
    parser.add_argument("checkpoints", nargs="+", type=Path, help="checkpoints (.pt)")
    parser.add_argument(
        "--val",
        nargs="+",
        metavar="SPEC",
        help="validation sets (default: those of the run that saved each checkpoint)",
    )
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    parser.add_argument("--json", type=Path, help="also write the scores here")
    parser.add_argument(
        "--per-frame",
        action="store_true",
        help="also write each frame's L_e, by set and sequence, into --json (for a bootstrap)",
    )
    args = parser.parse_args(argv)
    missing = [str(p) for p in args.checkpoints if not p.is_file()]
    if missing:
        print(f"horizon validate: no such checkpoint: {', '.join(missing)}", file=sys.stderr)
        return 2
    try:
        rows = score_checkpoints(args.checkpoints, args.val, args.threads, args.per_frame)
    except ValueError as exc:
        print(f"horizon validate: {exc}", file=sys.stderr)
        return 2
    for row in rows:
        sets = ", ".join(f"{Path(k).name} {100 * v:.2f}" for k, v in row["auc_by_set"].items())
        print(f"{100 * row['score']:6.2f} %  {row['checkpoint']}  ({sets})")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0
