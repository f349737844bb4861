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
Logs: ``OUT/steps.csv`` (per step), ``OUT/epochs.csv`` (per epoch, with data-wait vs compute
seconds), ``OUT/loss.png`` and ``OUT/train.log``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import random
import signal
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler

from horizon.baselines import TrainingMean
from horizon.losses import AdaptiveLoss
from horizon.models import HorizonNet, create_model, load_checkpoint, save_checkpoint

PAPER_FRAMES_PER_BATCH = 128
PAPER_LR_MAX = 0.1
LR_RANGE = 100.0  # lr_max / lr_min, the paper's 1e-1 -> 1e-3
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
# Only these arguments must match between a run and its resume (they change what is trained).
RESUME_KEYS = (
    "preset",
    "data",
    "epochs",
    "batch_sequences",
    "clip_length",
    "init_from",
    "clips_per_epoch",
    "seed",
    "lr",
    "warmup_steps",
    "loss",
    "model_option",
    "bn",
    "freeze_prefix",
    "channels_last",
    "optimizer",
)


class TrainingError(RuntimeError):
    """Training cannot start or continue (bad arguments, a resume that does not match)."""


# -- schedule -------------------------------------------------------------------------------------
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


# -- data order -----------------------------------------------------------------------------------
class EpochSampler(Sampler[int]):
    """A permutation of the clip indices drawn from ``(seed, epoch)``, optionally skipping a prefix
    (the clips a resumed epoch has already trained on)."""

    def __init__(self, size: int, seed: int, epoch: int, skip: int = 0) -> None:
        self.size, self.seed, self.epoch, self.skip = size, seed, epoch, skip

    def order(self) -> list[int]:
        generator = torch.Generator().manual_seed(self.seed * 100_003 + self.epoch)
        return torch.randperm(self.size, generator=generator).tolist()

    def __iter__(self) -> Iterator[int]:
        return iter(self.order()[self.skip :])

    def __len__(self) -> int:
        return max(0, self.size - self.skip)


def _worker_init(worker_id: int) -> None:
    # Each worker does its own pixel work single-threaded; the main process owns the cores' math.
    # (OpenCV is made single-threaded in the parent before any fork: calling cv2.setNumThreads in
    # a forked child whose parent already ran OpenCV's thread pool deadlocks.)
    torch.set_num_threads(1)
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)
    random.seed(seed)


# -- RNG state ------------------------------------------------------------------------------------
def _rng_state() -> dict[str, Any]:
    state: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


# -- model options ---------------------------------------------------------------------------------
def parse_model_options(options: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs (JSON values where they parse, else strings) for ``create_model``."""
    out: dict[str, Any] = {}
    for option in options:
        key, sep, value = option.partition("=")
        if not sep or not key:
            raise TrainingError(f"--model-option {option!r}: expected KEY=VALUE")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def set_batchnorm_mode(model: HorizonNet, mode: str) -> None:
    """Put BatchNorm layers that must not update their statistics into eval mode.

    ``freeze``: every backbone BatchNorm uses its (ImageNet) running statistics; its affine weights
    still train unless frozen. Clips of consecutive frames make poor batch statistics, and a
    pretrained backbone's are better. ``train``: normal BatchNorm. Either way, a BatchNorm whose
    parameters are frozen (``--freeze-prefix``) keeps its statistics too.
    """
    for name, module in model.named_modules():
        if not isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
            continue
        frozen = module.weight is not None and not module.weight.requires_grad
        if frozen or (mode == "freeze" and name.startswith("backbone.")):
            module.eval()


def freeze_parameters(model: HorizonNet, prefixes: Sequence[str]) -> int:
    """Stop training the parameters whose names start with any prefix (e.g. the high-resolution
    early backbone stages, whose backward pass is the costliest); returns how many were frozen."""
    count = 0
    for name, parameter in model.named_parameters():
        if any(name.startswith(prefix) for prefix in prefixes):
            parameter.requires_grad_(False)
            count += parameter.numel()
    if prefixes and not count:
        raise TrainingError(f"--freeze-prefix {list(prefixes)} matches no parameter name")
    return count


# -- the trainer -----------------------------------------------------------------------------------
class Trainer:
    """One training run in ``args.out`` (see the module docstring)."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.out = Path(args.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.device = torch.device(args.device or ("cuda" if torch.cuda.is_available() else "cpu"))
        if args.workers:
            import cv2

            cv2.setNumThreads(1)  # before any OpenCV work, so forked workers inherit no pool
        if self.device.type == "cpu":
            torch.set_num_threads(args.threads or os.cpu_count() or 1)
        elif args.threads:
            torch.set_num_threads(args.threads)
        self.stop_requested = False
        self.started = time.monotonic()
        self.last_checkpoint = self.started
        self.epoch = 0
        self.step_in_epoch = 0
        self.global_step = 0
        self.best_auc = -1.0
        self.history: list[dict[str, Any]] = []

        random.seed(args.seed)
        np.random.seed(args.seed)
        torch.manual_seed(args.seed)
        resume = self.out / "last.pt"
        overrides = parse_model_options(args.model_option)
        if args.resume and resume.is_file():
            self.model, extra = load_checkpoint(resume, map_location="cpu")
            self._check_resume(extra.get("args", {}))
        elif args.init_from:
            extra = {}
            self.model, _ = load_checkpoint(Path(args.init_from), map_location="cpu")
            if self.model.config.name != args.preset:
                raise TrainingError(
                    f"--init-from {args.init_from} holds preset {self.model.config.name!r}, "
                    f"not --preset {args.preset!r}"
                )
            differs = [
                f"{key}={value!r} (checkpoint: {getattr(self.model.config, key, None)!r})"
                for key, value in overrides.items()
                if getattr(self.model.config, key, None) != value
            ]
            if differs:
                raise TrainingError(
                    f"--model-option cannot change the architecture of --init-from "
                    f"{args.init_from}: {', '.join(differs)}"
                )
            self.log(f"weights from {args.init_from} (fresh optimizer, schedule and loss blend)")
        else:
            extra = {}
            self.model = create_model(args.preset, **overrides)
        self.model.to(self.device)
        if args.channels_last:
            # About 2x faster convolutions on CPU here (measured, see docs/training_plan.md).
            self.model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        frozen = freeze_parameters(self.model, args.freeze_prefix)
        config = self.model.config

        from horizon.data.datasets import ClipDataset, parse_spec

        self.dataset = ClipDataset(
            [parse_spec(spec) for spec in args.data],
            clip_length=args.clip_length,
            input_width=config.input_width,
            input_height=config.input_height,
            fit=config.fit,
            augment=not args.no_augment,
            seed=args.seed,
            clips_per_epoch=args.clips_per_epoch,
            cache_mb=args.cache_mb,
        )
        if args.preload:
            cached = self.dataset.preload()
            self.log(f"preloaded {cached} decoded frames (cache {args.cache_mb:g} MB)")
        if len(self.dataset) < args.batch_sequences:
            raise TrainingError(
                f"{len(self.dataset)} clips per epoch is fewer than one batch of "
                f"{args.batch_sequences}; lower --batch-sequences or raise --clips-per-epoch"
            )
        self.steps_per_epoch = len(self.dataset) // args.batch_sequences
        lr_max = args.lr if args.lr else default_lr(args.batch_sequences, args.clip_length)
        self.lr_max = lr_max
        self._plan_epochs(args.epochs)
        trainable = [p for p in self.model.parameters() if p.requires_grad]
        if args.optimizer == "sgd":
            self.optimizer: torch.optim.Optimizer = torch.optim.SGD(
                trainable, lr=self.schedule(0), momentum=0.9, weight_decay=args.weight_decay
            )
        else:
            self.optimizer = torch.optim.AdamW(
                trainable, lr=self.schedule(0), weight_decay=args.weight_decay
            )
        self.train_mean = TrainingMean.from_folders([parse_spec(s).path for s in args.data])
        if extra:
            self.optimizer.load_state_dict(extra["optimizer"])
            self.epoch = int(extra["epoch"])
            self.step_in_epoch = int(extra["step_in_epoch"])
            self.global_step = int(extra["global_step"])
            self.best_auc = float(extra.get("best_auc", -1.0))
            self.history = list(extra.get("history", []))
            self.elapsed_before = float(extra.get("elapsed_s", 0.0))
            self._plan_epochs(int(extra.get("planned_epochs", args.epochs)))
            _set_rng_state(extra["rng"])
            self.log(
                f"resumed from {resume}: epoch {self.epoch}, step {self.step_in_epoch}/"
                f"{self.steps_per_epoch}, global step {self.global_step}"
            )
        else:
            self.elapsed_before = 0.0
            for name in ("steps.csv", "epochs.csv"):
                (self.out / name).unlink(missing_ok=True)
        self.log(
            f"preset {config.name} ({sum(p.numel() for p in self.model.parameters()):,} params) "
            f"on {self.device} with {torch.get_num_threads()} threads, {args.workers} data workers; "
            f"{len(self.dataset)} clips/epoch x {args.epochs} epochs, B={args.batch_sequences} "
            f"S={args.clip_length}, {self.steps_per_epoch} steps/epoch, lr {lr_max:g} -> "
            f"{lr_max / LR_RANGE:g}, warm-up {args.warmup_steps} steps, BN {args.bn}, "
            f"{frozen:,} parameters frozen"
        )

    def _plan_epochs(self, epochs: int) -> None:
        """Set the run's length: the learning-rate cosine and the adaptive loss span it."""
        config = self.model.config
        self.planned_epochs = epochs
        self.total_steps = self.steps_per_epoch * epochs
        self.schedule = LearningRateSchedule(
            self.lr_max, self.lr_max / LR_RANGE, self.total_steps, self.args.warmup_steps
        )
        self.loss = AdaptiveLoss(
            epochs, aspect=config.input_width / config.input_height, mode=self.args.loss
        )

    def _fit_to_budget(self) -> None:
        """``--fit-minutes``: at an epoch end, shorten the plan when the remaining epochs (at the
        mean epoch time so far) would not fit the budget. The schedule then ends on time with its
        cosine completed, rather than being cut off at a high learning rate."""
        budget = 60.0 * self.args.fit_minutes
        if not budget or not self.history or self.epoch >= self.planned_epochs:
            return
        per_epoch = self.elapsed() / self.epoch
        affordable = int((budget - self.elapsed()) // per_epoch)
        if self.epoch + affordable < self.planned_epochs:
            planned = self.epoch + max(affordable, 1)  # at least one more, to end the cosine
            self.log(
                f"--fit-minutes {self.args.fit_minutes:g}: {per_epoch:.0f} s per epoch, so "
                f"{planned} epochs instead of {self.planned_epochs}"
            )
            self._plan_epochs(planned)

    # -- bookkeeping ---------------------------------------------------------------------------
    def log(self, message: str) -> None:
        line = f"[{time.strftime('%H:%M:%S')}] {message}"
        print(line, file=sys.stderr, flush=True)
        with (self.out / "train.log").open("a") as fh:
            fh.write(line + "\n")

    def _check_resume(self, saved: dict[str, Any]) -> None:
        current = vars(self.args)
        differs = [
            f"{key}: saved {saved.get(key)!r}, now {current.get(key)!r}"
            for key in RESUME_KEYS
            if key in saved and _normalise(saved[key]) != _normalise(current.get(key))
        ]
        if differs:
            raise TrainingError(
                f"{self.out / 'last.pt'} was trained with other settings; use the same arguments "
                f"or another --out ({'; '.join(differs)})"
            )

    def elapsed(self) -> float:
        return self.elapsed_before + time.monotonic() - self.started

    def _extra(self, full: bool) -> dict[str, Any]:
        extra: dict[str, Any] = {
            "epoch": self.epoch,
            "step_in_epoch": self.step_in_epoch,
            "global_step": self.global_step,
            "planned_epochs": self.planned_epochs,
            "best_auc": self.best_auc,
            "history": self.history,
            "args": {k: _normalise(v) for k, v in vars(self.args).items()},
            "train_mean": self.train_mean.to_dict(),
            "elapsed_s": self.elapsed(),
            "schedule": {
                "lr_max": self.schedule.lr_max,
                "lr_min": self.schedule.lr_min,
                "total_steps": self.schedule.total_steps,
                "warmup_steps": self.schedule.warmup_steps,
            },
        }
        if full:
            extra["optimizer"] = self.optimizer.state_dict()
            extra["rng"] = _rng_state()
        return extra

    def save_last(self) -> None:
        save_checkpoint(self.out / "last.pt", self.model, **self._extra(full=True))
        self.last_checkpoint = time.monotonic()

    def _append(self, name: str, fields: list[str], row: dict[str, Any]) -> None:
        path = self.out / name
        new = not path.exists()
        with path.open("a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=fields)
            if new:
                writer.writeheader()
            writer.writerow({k: row.get(k, "") for k in fields})

    def _should_stop(self) -> str | None:
        if self.stop_requested:
            return "a stop signal"
        if self.args.max_steps and self.global_step >= self.args.max_steps:
            return f"--max-steps {self.args.max_steps}"
        if self.args.max_minutes and self.elapsed() >= 60.0 * self.args.max_minutes:
            return f"--max-minutes {self.args.max_minutes}"
        return None

    # -- the loop -------------------------------------------------------------------------------
    def run(self) -> bool:
        """Train until the last epoch or a stop; returns whether all epochs are done."""
        from tqdm import tqdm

        tqdm.monitor_interval = 0  # no monitor thread alive while DataLoader workers fork
        args = self.args
        while self.epoch < self.planned_epochs:
            self.dataset.set_epoch(self.epoch)
            skip = self.step_in_epoch * args.batch_sequences
            loader = DataLoader(
                self.dataset,
                batch_size=args.batch_sequences,
                sampler=EpochSampler(len(self.dataset), args.seed, self.epoch, skip),
                num_workers=args.workers,
                drop_last=True,
                pin_memory=self.device.type == "cuda",
                worker_init_fn=_worker_init if args.workers else None,
                prefetch_factor=args.prefetch if args.workers else None,
                persistent_workers=False,
                # A worker that hangs (e.g. a fork-time lock) raises instead of stalling the run.
                timeout=300.0 if args.workers else 0.0,
                # Its own generator, so worker seeds never draw from (or depend on) the global RNG.
                generator=torch.Generator().manual_seed(args.seed * 100_003 + self.epoch + 1),
            )
            self.model.train()
            set_batchnorm_mode(self.model, args.bn)
            data_s = compute_s = 0.0
            losses: list[float] = []
            epoch_start = time.monotonic()
            stop_reason = None
            # Fork the workers before the progress bar exists: a forked tqdm lock can deadlock.
            iterator = iter(loader)
            bar = tqdm(
                total=self.steps_per_epoch,
                initial=self.step_in_epoch,
                desc=f"epoch {self.epoch + 1}/{self.planned_epochs}",
                unit="step",
                dynamic_ncols=True,
                mininterval=1.0 if sys.stderr.isatty() else 30.0,
                disable=args.quiet,
            )
            while self.step_in_epoch < self.steps_per_epoch:
                tic = time.perf_counter()
                try:
                    batch = next(iterator)
                except StopIteration:
                    break
                toc = time.perf_counter()
                loss_value, weight, lr = self._train_step(batch)
                done = time.perf_counter()
                data_s += toc - tic
                compute_s += done - toc
                losses.append(loss_value)
                self.step_in_epoch += 1
                self.global_step += 1
                self._append(
                    "steps.csv",
                    STEP_FIELDS,
                    {
                        "global_step": self.global_step,
                        "epoch": f"{self.epoch + self.step_in_epoch / self.steps_per_epoch:.4f}",
                        "loss": f"{loss_value:.6g}",
                        "lr": f"{lr:.6g}",
                        "loss_weight": f"{weight:.4f}",
                        "data_s": f"{toc - tic:.4f}",
                        "compute_s": f"{done - toc:.4f}",
                    },
                )
                bar.set_postfix(
                    loss=f"{np.mean(losses[-20:]):.4g}",
                    lr=f"{lr:.3g}",
                    data=f"{100 * data_s / max(data_s + compute_s, 1e-9):.0f}%",
                    refresh=False,
                )
                bar.update(1)
                if not math.isfinite(loss_value):
                    bar.close()
                    raise TrainingError(
                        f"loss is {loss_value} at global step {self.global_step}; lower --lr "
                        "or add --warmup-steps"
                    )
                stop_reason = self._should_stop()
                if stop_reason:
                    break
                if (
                    args.checkpoint_minutes
                    and time.monotonic() - self.last_checkpoint >= 60.0 * args.checkpoint_minutes
                ):
                    self.save_last()
            bar.close()
            del iterator, loader
            if self.step_in_epoch >= self.steps_per_epoch:
                self._end_epoch(losses, data_s, compute_s, time.monotonic() - epoch_start)
            else:
                self.save_last()
                self.log(
                    f"stopped by {stop_reason} at epoch {self.epoch}, step {self.step_in_epoch}/"
                    f"{self.steps_per_epoch}; resume with --resume"
                )
                return False
            if stop_reason:
                self.log(f"stopped by {stop_reason} after epoch {self.epoch}; resume with --resume")
                return bool(self.epoch >= self.planned_epochs)
        return True

    def _train_step(self, batch: dict[str, Any]) -> tuple[float, float, float]:
        frames = batch["frames"].to(self.device, non_blocking=True).float()
        true_offset = batch["offset"].to(self.device).float()
        true_slope = batch["slope"].to(self.device).float()
        lr = self.schedule(self.global_step)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        fractional_epoch = self.epoch + self.step_in_epoch / self.steps_per_epoch
        offset, slope, _ = self.model(frames)
        loss = self.loss(offset, slope, true_offset, true_slope, fractional_epoch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        if self.args.clip_grad:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.args.clip_grad)
        self.optimizer.step()
        return float(loss.detach()), self.loss.weight(fractional_epoch), lr

    def _end_epoch(
        self, losses: list[float], data_s: float, compute_s: float, wall_s: float
    ) -> None:
        args = self.args
        self.epoch += 1
        self.step_in_epoch = 0
        val_auc, val_error = (float("nan"), float("nan"))
        by_set: dict[str, float] = {}
        if args.val:
            by_set, val_error = self.validate()
            val_auc = float(np.mean(list(by_set.values()))) if by_set else float("nan")
        samples = len(losses) * args.batch_sequences
        row = {
            "epoch": self.epoch,
            "global_step": self.global_step,
            "train_loss": float(np.mean(losses)) if losses else float("nan"),
            "lr": self.schedule(max(0, self.global_step - 1)),
            "val_auc": val_auc,
            "val_mean_error": val_error,
            "val_auc_by_set": json.dumps({k: round(v, 5) for k, v in by_set.items()}),
            "data_s": round(data_s, 2),
            "compute_s": round(compute_s, 2),
            "data_fraction": round(data_s / max(data_s + compute_s, 1e-9), 4),
            "samples": samples,
            "samples_per_s": round(samples / max(wall_s, 1e-9), 3),
            "frames_per_s": round(samples * args.clip_length / max(wall_s, 1e-9), 3),
            "elapsed_s": round(self.elapsed(), 1),
        }
        self.history.append(row)
        self._append("epochs.csv", EPOCH_FIELDS, row)
        if args.val and math.isfinite(val_auc) and val_auc > self.best_auc:
            self.best_auc = val_auc
            save_checkpoint(self.out / "best.pt", self.model, **self._extra(full=False))
        self._fit_to_budget()
        self.save_last()
        self._plot()
        self.log(
            f"epoch {self.epoch}/{self.planned_epochs}: loss {row['train_loss']:.4g}, val AUC "
            f"{100 * val_auc:.2f}%, mean L_e {val_error:.4f}, {row['frames_per_s']} frames/s, "
            f"data wait {100 * row['data_fraction']:.1f}% of the loop"
        )

    def validate(self) -> tuple[dict[str, float], float]:
        """Validation AUC per ``--val`` spec and the mean ``L_e`` over all of them.

        Every sequence runs whole, its state carried. The selection score (``val_auc``, which picks
        ``best.pt``) is the mean of the per-spec AUCs, so a small real set weighs as much as a large
        synthetic one.
        """
        from horizon.data.datasets import iter_eval_sequences
        from horizon.geometry import Horizon, max_horizon_error
        from horizon.metrics import horizon_auc

        config = self.model.config
        self.model.eval()
        errors: dict[str, list[float]] = {}
        with torch.inference_mode():
            for spec in self.args.val:
                spec_errors = errors.setdefault(spec, [])
                for count, item in enumerate(
                    iter_eval_sequences(
                        spec, config.input_width, config.input_height, config.fit, 127
                    )
                ):
                    if self.args.val_max_sequences and count >= self.args.val_max_sequences:
                        break
                    state = None
                    predictions: list[tuple[float, float]] = []
                    for start in range(0, len(item), 16):
                        tensor = item.frames(start, min(len(item), start + 16))[None]
                        offset, slope, state = self.model(tensor.to(self.device).float(), state)
                        predictions += list(zip(offset[0].tolist(), slope[0].tolist(), strict=True))
                    for (o, s), fit, label in zip(predictions, item.fits, item.labels, strict=True):
                        estimate = fit.inverse(
                            Horizon.from_normalized(o, s, config.input_width, config.input_height)
                        )
                        spec_errors.append(max_horizon_error(estimate, label.horizon))
        self.model.train()
        set_batchnorm_mode(self.model, self.args.bn)
        everything = [e for values in errors.values() for e in values]
        if not everything:
            return {}, float("nan")
        by_set = {spec: horizon_auc(values) for spec, values in errors.items() if values}
        return by_set, float(np.mean(everything))

    def _plot(self) -> None:
        from horizon.plots import plot_loss_curve

        steps, losses = [], []
        with (self.out / "steps.csv").open() as fh:
            for row in csv.DictReader(fh):
                steps.append(float(row["global_step"]))
                losses.append(float(row["loss"]))
        val = [
            (h["global_step"], 1.0 - h["val_auc"]) for h in self.history if _finite(h["val_auc"])
        ]
        plot_loss_curve(
            steps,
            losses,
            self.out / "loss.png",
            val_steps=[v[0] for v in val],
            val_losses=[v[1] for v in val],
            title=f"{self.model.config.name}: loss (validation: 1 - AUC)",
        )


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _normalise(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_normalise(v) for v in value]
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="horizon train",
        description="Train a model preset on clips of one or more datasets (resumable).",
    )
    parser.add_argument("--preset", required=True, help="model preset (see 'horizon models')")
    parser.add_argument(
        "--data",
        nargs="+",
        required=True,
        metavar="SPEC",
        help="PATH[:weight] or rotate:PATH[:weight]",
    )
    parser.add_argument("--val", nargs="*", default=[], metavar="SPEC", help="validation datasets")
    parser.add_argument("--val-max-sequences", type=int, default=0, help="per spec; 0 = all")
    parser.add_argument("--epochs", type=int, required=True)
    parser.add_argument("--out", required=True, help="run folder (checkpoints and logs)")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument(
        "--init-from",
        metavar="CKPT",
        help="start from this checkpoint's weights (same preset) with a fresh optimizer, "
        "learning-rate schedule and loss blend: a second training stage",
    )
    parser.add_argument("--batch-sequences", type=int, default=4, help="clips per batch (B)")
    parser.add_argument("--clip-length", type=int, default=8, help="frames per clip (S)")
    parser.add_argument("--clips-per-epoch", type=int, default=None, help="default: the dataset's")
    parser.add_argument(
        "--lr", type=float, default=0.0, help="peak learning rate (default: 0.1 x B*S/128)"
    )
    parser.add_argument("--warmup-steps", type=int, default=0, help="linear warm-up steps")
    parser.add_argument(
        "--optimizer",
        choices=("sgd", "adamw"),
        default="sgd",
        help="sgd: the paper's (momentum 0.9); adamw: for short fine-tuning runs",
    )
    parser.add_argument("--weight-decay", type=float, default=1e-4)
    parser.add_argument("--clip-grad", type=float, default=0.0, help="max grad norm (0 = off)")
    parser.add_argument("--loss", choices=AdaptiveLoss.MODES, default="adaptive")
    parser.add_argument(
        "--bn",
        choices=("train", "freeze"),
        default="train",
        help="backbone BatchNorm: 'freeze' keeps its running statistics (for pretrained trunks)",
    )
    parser.add_argument(
        "--model-option", nargs="*", default=[], metavar="KEY=VALUE", help="preset overrides"
    )
    parser.add_argument(
        "--freeze-prefix",
        nargs="*",
        default=[],
        metavar="NAME",
        help="freeze parameters whose names start with these (e.g. backbone._conv_stem)",
    )
    parser.add_argument(
        "--channels-last",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="channels-last memory format (faster convolutions on CPU)",
    )
    parser.add_argument("--no-augment", action="store_true")
    parser.add_argument("--workers", type=int, default=1, help="data-loading worker processes")
    parser.add_argument(
        "--cache-mb", type=float, default=512.0, help="decoded-frame cache per process (MB)"
    )
    parser.add_argument(
        "--preload", action="store_true", help="decode frames into the cache before workers fork"
    )
    parser.add_argument("--prefetch", type=int, default=4, help="batches prefetched per worker")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: all cores)")
    parser.add_argument("--device", default=None, help="cpu or cuda (default: cuda if present)")
    parser.add_argument("--max-minutes", type=float, default=0.0, help="stop (resumably) after")
    parser.add_argument(
        "--fit-minutes",
        type=float,
        default=0.0,
        help="shorten the planned epochs at epoch ends so the whole schedule ends within this",
    )
    parser.add_argument("--max-steps", type=int, default=0, help="stop (resumably) at this step")
    parser.add_argument("--checkpoint-minutes", type=float, default=5.0, help="mid-epoch saves")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    trainer = Trainer(args)

    def request_stop(signum: int, _frame: Any) -> None:
        trainer.stop_requested = True
        trainer.log(f"signal {signum}: stopping after this step")

    previous = signal.signal(signal.SIGTERM, request_stop)
    try:
        finished = trainer.run()
    except KeyboardInterrupt:
        trainer.save_last()
        trainer.log("interrupted; last.pt saved, resume with --resume")
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    if finished:
        trainer.log(
            f"done: {trainer.epoch} epochs, {trainer.global_step} steps, {trainer.elapsed():.0f} s"
        )
    return 0
