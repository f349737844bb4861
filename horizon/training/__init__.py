"""``horizon train``: train a model preset on clips of one or more datasets, resumably.

The recipe follows the paper (Kluger et al., ICRA 2020, Sec. IV-A), scaled to the batch:

* batches of ``B`` clips of ``S`` consecutive frames (the paper: B·S = 128); every clip starts from
  the zero recurrent state;
* SGD, momentum 0.9, weight decay 1e-4; learning rate on a cosine from ``lr_max`` to
  ``lr_max / 100`` over all optimiser steps, after an optional linear warm-up. By default
  ``lr_max = 0.1 · B·S / 128`` (the paper's 0.1 at its batch, scaled linearly with the frames per
  batch, so 1e-1 -> 1e-3 becomes 1.25e-2 -> 1.25e-4 at B·S = 16); ``--lr`` overrides it;
* the adaptive loss (:class:`horizon.losses.AdaptiveLoss`) over the epochs, evaluated at the
  fractional epoch of every step.

State: ``OUT/last.pt`` (model, optimiser, RNG states, epoch, step within the epoch, global step,
the arguments, the history) is written atomically at every epoch end, every ``--checkpoint-minutes``
and when stopping early (``--max-minutes``, ``--max-steps``, SIGTERM, Ctrl-C); ``--resume``
continues from it exactly, mid-epoch included: the clip order is a permutation drawn from
``(seed, epoch)`` and the data pipeline's augmentation from ``(seed, epoch, index)``, so a resumed
run sees the same batches. ``OUT/best.pt`` holds the weights with the best validation score: the
mean over the ``--val`` specs of each one's AUC (``epochs.csv`` has each in ``val_auc_by_set``).
``--ema DECAY`` also keeps a moving average of the weights (:mod:`~horizon.training.ema`), saved
as ``OUT/ema.pt`` at every epoch end (validation and ``best.pt`` stay on the trained weights).
Logs: ``OUT/steps.csv`` (per step), ``OUT/epochs.csv`` (per epoch, with data-wait vs compute
seconds), ``OUT/loss.png`` and ``OUT/train.log``.

Modules: :mod:`~horizon.training.trainer` (the loop), :mod:`~horizon.training.schedule` (learning
rate and clip order), :mod:`~horizon.training.checkpointing` (what ``last.pt`` holds, resume
checks), :mod:`~horizon.training.ema` (the weight average), :mod:`~horizon.training.runlog` (logs
and plots), :mod:`~horizon.training.budget` (when to stop), :mod:`~horizon.training.validation`,
:mod:`~horizon.training.model_setup` (what trains) and :mod:`~horizon.training.cli`.
"""

from __future__ import annotations

from horizon.training.budget import epochs_that_fit, stop_reason
from horizon.training.checkpointing import RESUME_KEYS, check_resume
from horizon.training.cli import build_parser, main
from horizon.training.ema import WeightAverage, effective_decay
from horizon.training.errors import TrainingError
from horizon.training.model_setup import (
    freeze_parameters,
    parameter_groups,
    parse_model_options,
    set_batchnorm_mode,
)
from horizon.training.runlog import EPOCH_FIELDS, STEP_FIELDS, RunLog
from horizon.training.schedule import (
    LR_RANGE,
    PAPER_FRAMES_PER_BATCH,
    PAPER_LR_MAX,
    EpochSampler,
    LearningRateSchedule,
    default_lr,
)
from horizon.training.trainer import Trainer
from horizon.training.validation import validate

__all__ = [
    "EPOCH_FIELDS",
    "LR_RANGE",
    "PAPER_FRAMES_PER_BATCH",
    "PAPER_LR_MAX",
    "RESUME_KEYS",
    "STEP_FIELDS",
    "EpochSampler",
    "LearningRateSchedule",
    "RunLog",
    "Trainer",
    "TrainingError",
    "WeightAverage",
    "build_parser",
    "check_resume",
    "default_lr",
    "effective_decay",
    "epochs_that_fit",
    "freeze_parameters",
    "main",
    "parameter_groups",
    "parse_model_options",
    "set_batchnorm_mode",
    "stop_reason",
    "validate",
]
