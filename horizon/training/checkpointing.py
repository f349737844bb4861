"""What a run's ``last.pt`` holds beyond the weights, and the check that a resume matches it.

``last.pt`` carries the optimiser, the RNG states, the counters (epoch, step within the epoch,
global step), the planned epochs, the arguments, the history and, with ``--ema``, the weight
average; ``best.pt`` the same without the optimiser, RNG states and average.
"""

from __future__ import annotations

import argparse
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from horizon.training.errors import TrainingError

# Only these arguments must match between a run and its resume (they change what is trained).
RESUME_KEYS = (
    "preset",
    "data",
    "motion_from",
    "mount_deg",
    "epochs",
    "batch_sequences",
    "clip_length",
    "init_from",
    "clips_per_epoch",
    "seed",
    "lr",
    "lr_scale",
    "warmup_steps",
    "loss",
    "model_option",
    "bn",
    "freeze_prefix",
    "channels_last",
    "optimizer",
    "ema",
    "state_reset",
    "temporal_weight",
    "temporal_prefix",
    "qat",
    "content_shape",
    "qat_calibration_steps",
)
# Of those, these may be switched on at a resume of a run saved without them (then stay fixed).
ADDABLE_KEYS = ("ema",)


def rng_state() -> dict[str, Any]:
    """Every RNG the loop draws from (Python, numpy, torch, CUDA when present)."""
    state: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` saved."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def normalise(value: Any) -> Any:
    """Tuples as lists, so saved and parsed arguments compare equal."""
    if isinstance(value, tuple | list):
        return [normalise(v) for v in value]
    return value


def saved_arguments(args: argparse.Namespace) -> dict[str, Any]:
    """The arguments as a checkpoint stores them."""
    return {k: normalise(v) for k, v in vars(args).items()}


def check_resume(saved: dict[str, Any], args: argparse.Namespace, checkpoint: Path) -> None:
    """Refuse to resume ``checkpoint`` with arguments that change what is trained.

    Raises:
        TrainingError: naming each differing argument with its saved and current value.
    """
    current = vars(args)
    differs = [
        f"{key}: saved {saved.get(key)!r}, now {current.get(key)!r}"
        for key in RESUME_KEYS
        if key in saved
        and normalise(saved[key]) != normalise(current.get(key))
        and not (key in ADDABLE_KEYS and not saved[key])
    ]
    if differs:
        raise TrainingError(
            f"{checkpoint} was trained with other settings; use the same arguments "
            f"or another --out ({'; '.join(differs)})"
        )
