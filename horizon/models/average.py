"""Weight averaging of checkpoints of one run (a "model soup" / SWA over saved epochs).

Averaging the weights of several checkpoints of the same network (same preset, one training run,
so they lie in one basin) often scores better and varies less than any one of them. Floating-point
tensors are averaged (optionally weighted); integer buffers (BatchNorm's ``num_batches_tracked``)
are taken from the first checkpoint. The result is an ordinary checkpoint that keeps the training
record of the latest input (its ``train_mean``, arguments, schedule and history; not its optimiser
state) plus ``averaged_from``: evaluate it with ``horizon evaluate`` and let the selection rule
decide, like any other candidate.

    python -m horizon.models.average A.pt B.pt [--weights 0.5 0.5] --out SOUP.pt
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from horizon.models.checkpoint import load_checkpoint, save_checkpoint
from horizon.models.errors import ModelError
from horizon.models.networks import HorizonNet

# what an averaged checkpoint keeps of its latest input's training record
RECORD_KEYS = ("global_step", "elapsed_s", "schedule", "train_mean", "args", "history")


def average_checkpoints(
    paths: Sequence[Path], weights: Sequence[float] | None = None
) -> tuple[HorizonNet, dict[str, Any]]:
    """The network whose floating-point weights are the (weighted) mean of ``paths``' weights,
    and the training record (:data:`RECORD_KEYS`) of the input with the most optimiser steps.

    Raises:
        ModelError: fewer than one path, weights that do not match or do not sum to a positive
            number, or checkpoints of different configurations.
    """
    if not paths:
        raise ModelError("average: give at least one checkpoint")
    weights = list(weights) if weights is not None else [1.0] * len(paths)
    if len(weights) != len(paths):
        raise ModelError(f"average: {len(paths)} checkpoints but {len(weights)} weights")
    if any(w < 0 for w in weights) or sum(weights) <= 0:
        raise ModelError(f"average: weights must be >= 0 with a positive sum, got {weights}")
    total = float(sum(weights))
    model, extra = load_checkpoint(paths[0])
    states, record = [model.state_dict()], extra
    for path in paths[1:]:
        other, extra = load_checkpoint(path)
        if other.config != model.config:
            raise ModelError(
                f"average: {path} is a {other.config.name} checkpoint with another configuration "
                f"than {paths[0]} ({model.config.name})"
            )
        states.append(other.state_dict())
        if extra.get("global_step", 0) > record.get("global_step", 0):
            record = extra
    averaged = {}
    for key, first in states[0].items():
        if first.is_floating_point():
            averaged[key] = sum(
                w / total * s[key].double() for w, s in zip(weights, states, strict=True)
            )
            averaged[key] = averaged[key].to(first.dtype)
        else:
            averaged[key] = first.clone()
    model.load_state_dict(averaged, strict=True)
    return model, {key: record[key] for key in RECORD_KEYS if key in record}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m horizon.models.average", description=__doc__)
    parser.add_argument("checkpoints", type=Path, nargs="+")
    parser.add_argument("--weights", type=float, nargs="+", help="default: equal")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    try:
        model, record = average_checkpoints(args.checkpoints, args.weights)
    except ModelError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    save_checkpoint(
        args.out,
        model,
        **record,
        averaged_from=[str(p) for p in args.checkpoints],
        averaged_weights=args.weights or [1.0] * len(args.checkpoints),
    )
    print(f"wrote {args.out}: the mean of {len(args.checkpoints)} checkpoints")
    return 0


if __name__ == "__main__":
    torch.set_num_threads(1)
    sys.exit(main())
