"""The learning-rate schedule and the order of clips: pure functions of (step) and (seed, epoch),
so a resumed run needs only its counters to continue exactly."""

from __future__ import annotations

import math
import random
import signal
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Sampler

PAPER_FRAMES_PER_BATCH = 128
PAPER_LR_MAX = 0.1
LR_RANGE = 100.0  # lr_max / lr_min, the paper's 1e-1 -> 1e-3


@dataclass(frozen=True)
class LearningRateSchedule:
    """Linear warm-up from ``lr_max / LR_RANGE`` to ``lr_max``, then a cosine to ``lr_min``.

    A pure function of the global step, so resuming needs only the step.
    """

    lr_max: float
    lr_min: float
    total_steps: int
    warmup_steps: int = 0

    def __call__(self, step: int) -> float:
        if self.warmup_steps and step < self.warmup_steps:
            start = self.lr_max / LR_RANGE
            return start + (self.lr_max - start) * step / self.warmup_steps
        span = max(1, self.total_steps - self.warmup_steps - 1)
        progress = min(1.0, max(0.0, (step - self.warmup_steps) / span))
        return self.lr_min + 0.5 * (self.lr_max - self.lr_min) * (
            1.0 + math.cos(math.pi * progress)
        )


def default_lr(batch_sequences: int, clip_length: int) -> float:
    """The paper's peak learning rate scaled linearly with the frames per batch."""
    return PAPER_LR_MAX * batch_sequences * clip_length / PAPER_FRAMES_PER_BATCH


class EpochSampler(Sampler[int]):
    """A permutation of the clip indices drawn from ``(seed, epoch)``, optionally skipping a prefix
    (the clips a resumed epoch has already trained on); with ``shuffle`` False the indices in
    order (a dataset that shuffles its own epoch, e.g. in batches of one shape)."""

    def __init__(
        self, size: int, seed: int, epoch: int, skip: int = 0, shuffle: bool = True
    ) -> None:
        self.size, self.seed, self.epoch, self.skip = size, seed, epoch, skip
        self.shuffle = shuffle

    def order(self) -> list[int]:
        if not self.shuffle:
            return list(range(self.size))
        generator = torch.Generator().manual_seed(self.seed * 100_003 + self.epoch)
        return torch.randperm(self.size, generator=generator).tolist()

    def __iter__(self) -> Iterator[int]:
        return iter(self.order()[self.skip :])

    def __len__(self) -> int:
        return max(0, self.size - self.skip)


def worker_init(worker_id: int) -> None:
    # Each worker does its own pixel work single-threaded; the main process owns the cores' math.
    # (OpenCV is made single-threaded in the parent before any fork: calling cv2.setNumThreads in
    # a forked child whose parent already ran OpenCV's thread pool deadlocks.)
    torch.set_num_threads(1)
    # A SIGTERM sent to the whole process group (kill -- -PGID, pkill -f) is the main process's to
    # handle (finish the step, save last.pt); a worker dying of it would crash the run unsaved.
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)
    random.seed(seed)
