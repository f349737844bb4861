"""An exponential moving average of a model's weights over the optimiser steps (``--ema``).

With batches of two clips the weights at any one step are noisy; the average over the last few
hundred steps is a cheaper cut of that noise than more data per step. After step ``n`` (counting
from the first update) each floating-point entry of the state dict becomes

    ema <- d_n * ema + (1 - d_n) * weights,    d_n = min(decay, (1 + n) / (10 + n)),

the usual warm-up of the decay, so the first updates are not dominated by the starting weights.
Integer buffers (BatchNorm's batch counters) are copied. The average never feeds back into
training: it only changes what is saved.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import torch
from torch import nn


def effective_decay(decay: float, updates: int) -> float:
    """The decay used by the ``updates``-th update (1-based): ``min(decay, (1+n)/(10+n))``."""
    return min(decay, (1.0 + updates) / (10.0 + updates))


class WeightAverage:
    """The moving average of ``model``'s state dict (see the module docstring)."""

    def __init__(self, model: nn.Module, decay: float, state: dict[str, Any] | None = None):
        if not 0.0 < decay < 1.0:
            raise ValueError(f"the EMA decay must lie in (0, 1), not {decay}")
        self.decay = decay
        if state is None:
            self.updates = 0
            self.weights = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            self.updates = int(state["updates"])
            self.weights = {k: v.detach().clone() for k, v in state["weights"].items()}
            if self.weights.keys() != model.state_dict().keys():
                raise ValueError("the saved EMA does not hold this model's weights")

    def update(self, model: nn.Module) -> None:
        """Fold the model's current weights into the average (after an optimiser step)."""
        self.updates += 1
        keep = effective_decay(self.decay, self.updates)
        with torch.no_grad():
            for key, value in model.state_dict().items():
                average = self.weights[key]
                if average.is_floating_point():
                    average.lerp_(value.detach(), 1.0 - keep)
                else:
                    average.copy_(value)

    def state_dict(self) -> dict[str, Any]:
        """What ``last.pt`` keeps, so a resumed run continues the same average."""
        return {"decay": self.decay, "updates": self.updates, "weights": self.weights}

    @contextmanager
    def swapped_into(self, model: nn.Module) -> Iterator[nn.Module]:
        """Load the average into ``model`` for the ``with`` block, then restore its weights."""
        current = {k: v.detach().clone() for k, v in model.state_dict().items()}
        model.load_state_dict(self.weights)
        try:
            yield model
        finally:
            model.load_state_dict(current)
