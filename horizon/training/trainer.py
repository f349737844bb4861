"""The training loop of ``horizon train`` (see :mod:`horizon.training` for the recipe).

:class:`Trainer` owns one run folder: it builds the model, data and optimiser (or restores them
from ``last.pt``), steps through the epochs, validates and checkpoints at their ends and stops
resumably. Schedule, checkpoint contents, logs, budget and validation live in their own modules.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from horizon.baselines import TrainingMean
from horizon.losses import AdaptiveLoss, error_change
from horizon.models import (
    create_model,
    load_checkpoint,
    moment_pooled,
    quantized,
    save_checkpoint,
)
from horizon.models.errors import ModelError
from horizon.training.budget import epochs_that_fit, stop_reason
from horizon.training.checkpointing import (
    check_resume,
    rng_state,
    saved_arguments,
    set_rng_state,
)
from horizon.training.ema import WeightAverage
from horizon.training.errors import TrainingError
from horizon.training.model_setup import (
    INPUT_SHAPE_FIELDS,
    freeze_parameters,
    init_from_other_preset,
    parameter_groups,
    parse_model_options,
    set_batchnorm_mode,
)
from horizon.training.runlog import RunLog
from horizon.training.schedule import (
    LR_RANGE,
    EpochSampler,
    LearningRateSchedule,
    default_lr,
    worker_init,
)
from horizon.training.validation import content_rule, validate


def epoch_bar(total: int, initial: int, desc: str, *, quiet: bool) -> Any:
    """The epoch's step bar on stderr: off when ``quiet``, and off when stderr is no terminal.

    ``disable=None`` is tqdm's own test (``isatty``), so a redirected run (``> log``) writes no
    carriage-return redraws, only the run's own log lines.
    """
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        desc=desc,
        unit="step",
        dynamic_ncols=True,
        mininterval=1.0,
        disable=True if quiet else None,
    )


class Trainer:
    """One training run in ``args.out`` (see the module docstring)."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.out = Path(args.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.runlog = RunLog(self.out)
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
            check_resume(extra.get("args", {}), args, resume)
        elif args.init_from:
            extra = {}
            self.model, _ = load_checkpoint(Path(args.init_from), map_location="cpu")
            if overrides.get("pool") == "moment" and self.model.config.pool == "mean":
                self.model = moment_pooled(self.model)
                self.log("moment pooling added to --init-from's head (its moment weights at zero)")
            if self.model.config.name != args.preset:
                source = self.model
                self.model = create_model(args.preset, **{**overrides, "init": "random"})
                self.model.config = self.model.config.replace(init=source.config.init)
                fresh = init_from_other_preset(source, self.model)
                self.log(
                    f"preset {source.config.name} weights from {args.init_from}; fresh: "
                    f"{', '.join(fresh) or 'none'} (output projections at zero)"
                )
            # The input shape owns no weight (global pooling; convolutions of any size), so a
            # second stage may fine-tune at another one; anything else is architecture.
            shape = {
                key: overrides[key]
                for key in INPUT_SHAPE_FIELDS
                if key in overrides and overrides[key] != getattr(self.model.config, key)
            }
            if shape:
                self.model.config = self.model.config.replace(**shape)
                self.log(
                    "input shape changed from --init-from's: "
                    + ", ".join(f"{key}={value!r}" for key, value in shape.items())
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
        self._setup_qat()
        self.model.to(self.device)
        if args.channels_last:
            # About 2x faster convolutions on CPU here (measured, see docs/training_plan.md).
            self.model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        frozen = freeze_parameters(self.model, args.freeze_prefix)
        config = self.model.config

        from horizon.data.datasets import MOUNT_DEG, ClipDataset, parse_spec
        from horizon.data.kitti import drive_up_vectors

        motions = [drive_up_vectors(Path(drive)) for drive in args.motion_from]
        self.input_shape = content_rule(getattr(args, "content_shape", None))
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
            motions=motions,
            mount_deg=tuple(args.mount_deg) if args.mount_deg else MOUNT_DEG,
            input_shape=self.input_shape,
            batch_size=args.batch_sequences,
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
        groups = parameter_groups(self.model, args.lr_scale, args.weight_decay)
        if args.optimizer == "sgd":
            self.optimizer: torch.optim.Optimizer = torch.optim.SGD(
                groups, lr=self.schedule(0), momentum=0.9
            )
        else:
            self.optimizer = torch.optim.AdamW(groups, lr=self.schedule(0))
        if args.lr_scale:
            self.log(
                "learning-rate scales: "
                + ", ".join(
                    f"x{g['lr_scale']:g} on {sum(p.numel() for p in g['params']):,} parameters"
                    for g in groups
                )
                + f" ({' '.join(args.lr_scale)})"
            )
        if not 0.0 <= args.temporal_weight < math.inf:
            raise TrainingError(f"--temporal-weight {args.temporal_weight:g}: a finite weight >= 0")
        if args.temporal_weight and args.clip_length < 2:
            raise TrainingError(
                "--temporal-weight needs clips of at least 2 frames (--clip-length)"
            )
        self.temporal_parameters = [
            p
            for n, p in self.model.named_parameters()
            if p.requires_grad and n.startswith(tuple(args.temporal_prefix))
        ]
        if args.temporal_prefix and not args.temporal_weight:
            raise TrainingError("--temporal-prefix applies to --temporal-weight's term; give both")
        if args.temporal_prefix and not self.temporal_parameters:
            raise TrainingError(
                f"--temporal-prefix {' '.join(args.temporal_prefix)}: no trainable parameter name "
                "starts with it"
            )
        if not 0.0 <= args.state_reset < 1.0:
            raise TrainingError(f"--state-reset {args.state_reset:g}: a probability in [0, 1)")
        if args.state_reset and not (config.kind == "temporal" and config.stateful):
            raise TrainingError(
                f"--state-reset needs a ConvLSTM network with state; {args.preset} has none"
            )
        self.train_mean = TrainingMean.from_folders([parse_spec(s).path for s in args.data])
        self.ema: WeightAverage | None = None
        if args.ema and not 0.0 < args.ema < 1.0:
            raise TrainingError(f"--ema {args.ema:g}: the decay must lie in (0, 1), e.g. 0.995")
        if args.ema:
            self.ema = WeightAverage(self.model, args.ema, extra.get("ema"))
            if extra and "ema" not in extra:
                self.log(
                    f"--ema {args.ema:g}: the average starts at global step "
                    f"{int(extra['global_step'])} (the checkpoint holds none)"
                )
        if extra:
            self.optimizer.load_state_dict(extra["optimizer"])
            self.epoch = int(extra["epoch"])
            self.step_in_epoch = int(extra["step_in_epoch"])
            self.global_step = int(extra["global_step"])
            self.best_auc = float(extra.get("best_auc", -1.0))
            self.history = list(extra.get("history", []))
            self.elapsed_before = float(extra.get("elapsed_s", 0.0))
            self._plan_epochs(int(extra.get("planned_epochs", args.epochs)))
            set_rng_state(extra["rng"])
            redone = self.runlog.resume_at(self.global_step)
            self.log(
                f"resumed from {resume}: epoch {self.epoch}, step {self.step_in_epoch}/"
                f"{self.steps_per_epoch}, global step {self.global_step}"
                + (f" ({redone} log rows past the checkpoint dropped)" if redone else "")
            )
        else:
            self.elapsed_before = 0.0
            self.runlog.start_fresh()
        self.log(
            f"preset {config.name} ({sum(p.numel() for p in self.model.parameters()):,} params) "
            f"on {self.device} with {torch.get_num_threads()} threads, {args.workers} data workers; "
            f"{len(self.dataset)} clips/epoch x {args.epochs} epochs, B={args.batch_sequences} "
            f"S={args.clip_length}, {self.steps_per_epoch} steps/epoch, lr {lr_max:g} -> "
            f"{lr_max / LR_RANGE:g}, warm-up {args.warmup_steps} steps, BN {args.bn}, "
            f"{frozen:,} parameters frozen"
        )

    def _setup_qat(self) -> None:
        """``--qat``: make the trunk quantisation-aware (BatchNorm folded, fake int8); its ranges
        are calibrated at the start of :meth:`run` (:meth:`_calibrate_qat`)."""
        args = self.args
        if args.qat_calibration_steps < 1:
            raise TrainingError(
                f"--qat-calibration-steps {args.qat_calibration_steps}: at least one batch"
            )
        if not args.qat:
            if self.model.config.qat:
                self.log("the network is quantisation-aware (its checkpoint's config): QAT goes on")
            return
        if self.model.config.qat:
            return  # resumed, or started from a QAT checkpoint: folded and calibrated already
        try:
            self.model.quantize_trunk()
        except ModelError as exc:
            raise TrainingError(f"--qat: {exc}") from exc
        self.log(
            f"--qat: trunk quantisation-aware, {len(quantized.quantized_convs(self.model))} convs "
            "with BatchNorm folded, int8 weights and uint8 activations"
        )

    def _calibrate_qat(self) -> None:
        """Observe the activation ranges over ``--qat-calibration-steps`` batches of epoch 0's
        clips (forward only), then freeze them; a fresh weight average restarts from here."""
        steps = self.args.qat_calibration_steps
        self.dataset.set_epoch(0)
        self.model.eval()
        seen = 0
        with quantized.observing(self.model), torch.no_grad():
            for batch in self._loader(0, 0):
                self.model(batch["frames"].to(self.device, non_blocking=True).float())
                seen += 1
                if seen >= steps:
                    break
        count = quantized.freeze(self.model)
        self.log(
            f"--qat: {count} activation ranges calibrated on {seen} batches "
            f"({seen * self.args.batch_sequences * self.args.clip_length} frames) and frozen"
        )
        if self.ema is not None and self.ema.updates == 0:
            self.ema = WeightAverage(self.model, self.args.ema)

    def _loader(self, epoch: int, skip: int) -> DataLoader[Any]:
        """Epoch ``epoch``'s clips in their order, the first ``skip`` left out."""
        args = self.args
        return DataLoader(
            self.dataset,
            batch_size=args.batch_sequences,
            # content-shaped: the dataset's clips come shuffled in batches of one shape already
            sampler=EpochSampler(
                len(self.dataset), args.seed, epoch, skip, shuffle=self.input_shape is None
            ),
            num_workers=args.workers,
            drop_last=True,
            pin_memory=self.device.type == "cuda",
            worker_init_fn=worker_init if args.workers else None,
            prefetch_factor=args.prefetch if args.workers else None,
            persistent_workers=False,
            # A worker that hangs (e.g. a fork-time lock) raises instead of stalling the run.
            timeout=300.0 if args.workers else 0.0,
            # Its own generator, so worker seeds never draw from (or depend on) the global RNG.
            generator=torch.Generator().manual_seed(args.seed * 100_003 + epoch + 1),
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
        """``--fit-minutes``: at an epoch end, shorten the plan when the remaining epochs would
        not fit the budget (:func:`horizon.training.budget.epochs_that_fit`)."""
        if not self.history:
            return
        planned = epochs_that_fit(
            self.elapsed(), self.epoch, self.planned_epochs, 60.0 * self.args.fit_minutes
        )
        if planned is not None:
            self.log(
                f"--fit-minutes {self.args.fit_minutes:g}: {self.elapsed() / self.epoch:.0f} s per "
                f"epoch, so {planned} epochs instead of {self.planned_epochs}"
            )
            self._plan_epochs(planned)

    # -- bookkeeping ---------------------------------------------------------------------------
    def log(self, message: str) -> None:
        self.runlog.message(message)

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
            "args": saved_arguments(self.args),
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
            extra["rng"] = rng_state()
            if self.ema is not None:
                extra["ema"] = self.ema.state_dict()
        return extra

    def save_last(self) -> None:
        save_checkpoint(self.out / "last.pt", self.model, **self._extra(full=True))
        self.last_checkpoint = time.monotonic()

    def _should_stop(self) -> str | None:
        return stop_reason(
            self.stop_requested,
            self.global_step,
            self.elapsed(),
            self.args.max_steps,
            self.args.max_minutes,
        )

    # -- the loop -------------------------------------------------------------------------------
    def run(self) -> bool:
        """Train until the last epoch or a stop; returns whether all epochs are done."""
        from tqdm import tqdm

        tqdm.monitor_interval = 0  # no monitor thread alive while DataLoader workers fork
        args = self.args
        if self.model.config.qat and not quantized.is_calibrated(self.model):
            self._calibrate_qat()
        while self.epoch < self.planned_epochs:
            self.dataset.set_epoch(self.epoch)
            skip = self.step_in_epoch * args.batch_sequences
            loader = self._loader(self.epoch, skip)
            self.model.train()
            set_batchnorm_mode(self.model, args.bn)
            data_s = compute_s = 0.0
            losses: list[float] = []
            epoch_start = time.monotonic()
            stop_reason = None
            # Fork the workers before the progress bar exists: a forked tqdm lock can deadlock.
            iterator = iter(loader)
            bar = epoch_bar(
                self.steps_per_epoch,
                self.step_in_epoch,
                f"epoch {self.epoch + 1}/{self.planned_epochs}",
                quiet=args.quiet,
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
                self.runlog.step(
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
            group["lr"] = lr * group.get("lr_scale", 1.0)
        fractional_epoch = self.epoch + self.step_in_epoch / self.steps_per_epoch
        offset, slope, _ = self.model(frames, reset=self._resets(frames))
        # the lines live in this batch's input (a content-shaped run's shape changes by batch)
        aspect = frames.shape[-1] / frames.shape[-2]
        loss = self.loss(offset, slope, true_offset, true_slope, fractional_epoch, aspect)
        self.optimizer.zero_grad(set_to_none=True)
        total: torch.Tensor = loss
        if self.args.temporal_weight:
            change = error_change(offset, slope, true_offset, true_slope, aspect)
            term = change.mean() * self.args.temporal_weight
            if self.temporal_parameters:  # --temporal-prefix: the term trains only these
                term.backward(inputs=self.temporal_parameters, retain_graph=True)
            else:
                total = loss + term
            loss = loss.detach() + term.detach()
        total.backward()  # type: ignore[no-untyped-call]
        if self.args.clip_grad:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.args.clip_grad)
        self.optimizer.step()
        if self.ema is not None:
            self.ema.update(self.model)
        return float(loss.detach()), self.loss.weight(fractional_epoch), lr

    def _resets(self, frames: torch.Tensor) -> torch.Tensor | None:
        """``--state-reset``'s (B, S) mask for this step, drawn from (seed, global step) only."""
        if not self.args.state_reset:
            return None
        generator = torch.Generator().manual_seed(self.args.seed * 1_000_003 + self.global_step)
        draw = torch.rand(frames.shape[:2], generator=generator)
        mask: torch.Tensor = draw < float(self.args.state_reset)
        return mask.to(frames.device)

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
        self.runlog.epoch(row)
        if args.val and math.isfinite(val_auc) and val_auc > self.best_auc:
            self.best_auc = val_auc
            save_checkpoint(self.out / "best.pt", self.model, **self._extra(full=False))
        if args.keep_epochs:
            name = f"epoch_{self.epoch:03d}.pt"
            save_checkpoint(self.out / "epochs" / name, self.model, **self._extra(full=False))
        if self.ema is not None:
            self._save_ema(self.ema)
        self._fit_to_budget()
        self.save_last()
        self._plot()
        self.log(
            f"epoch {self.epoch}/{self.planned_epochs}: loss {row['train_loss']:.4g}, val AUC "
            f"{100 * val_auc:.2f}%, mean L_e {val_error:.4f}, {row['frames_per_s']} frames/s, "
            f"data wait {100 * row['data_fraction']:.1f}% of the loop"
        )

    def _save_ema(self, ema: WeightAverage) -> None:
        """``OUT/ema.pt`` (and, with ``--keep-epochs``, ``OUT/epochs/epoch_NNN_ema.pt``): the
        moving average of the weights at this epoch's end, for evaluation and export."""
        extra = {
            **self._extra(full=False),
            "ema_decay": ema.decay,
            "ema_updates": ema.updates,
        }
        with ema.swapped_into(self.model):
            save_checkpoint(self.out / "ema.pt", self.model, **extra)
            if self.args.keep_epochs:
                name = f"epoch_{self.epoch:03d}_ema.pt"
                save_checkpoint(self.out / "epochs" / name, self.model, **extra)

    def validate(self) -> tuple[dict[str, float], float]:
        """AUC per ``--val`` spec and the mean ``L_e`` (:func:`horizon.training.validation.validate`)."""
        result = validate(
            self.model,
            self.args.val,
            self.device,
            self.args.val_max_sequences,
            input_shape=self.input_shape,
        )
        self.model.train()
        set_batchnorm_mode(self.model, self.args.bn)
        return result

    def _plot(self) -> None:
        self.runlog.plot(self.history, f"{self.model.config.name}: loss (validation: 1 - AUC)")
