"""What a training step costs, per option, measured side by side (issue 15: speed per CPU-hour).

Times one optimiser step (forward, backward, AdamW) of a preset on random frames for each way of
freezing the trunk, interleaved round-robin so machine load hits every option alike, and the
feature-cache alternative: the backbone up to block K run once without gradients (the price of
adding a view to a feature bank) and the trainable rest run with gradients (the price of a
training step over cached features).

    .venv/bin/python bench/train_step.py --threads 1 --rounds 5 --out runs/bench_train_step.json

Reports ms per step and frames/s per option, and each option's speed-up over the first.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch

from horizon.models import HorizonNet, create_model
from horizon.training import freeze_parameters, set_batchnorm_mode


def _freeze_through(block: int) -> list[str]:
    """Prefixes freezing the stem and EfficientNet blocks 0..block."""
    return ["backbone._conv_stem", "backbone._bn0"] + [
        f"backbone._blocks.{i}." for i in range(block + 1)
    ]


def _make_step(preset: str, frozen_through: int, batch: int, clip: int) -> Callable[[], None]:
    model: HorizonNet = create_model(preset)
    model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    freeze_parameters(model, _freeze_through(frozen_through))
    model.train()
    set_batchnorm_mode(model, "freeze")
    config = model.config
    frames = torch.rand(batch, clip, 3, config.input_height, config.input_width) * 255
    target = torch.zeros(batch, clip)
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)

    def step() -> None:
        offset, slope, _ = model(frames)
        loss = torch.nn.functional.huber_loss(offset, target) + torch.nn.functional.huber_loss(
            slope, target
        )
        optimizer.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        optimizer.step()

    return step


def _make_cached(preset: str, cut: int, batch: int, clip: int) -> dict[str, Callable[[], None]]:
    """Bank building (backbone to block ``cut``, no grad) and a step over cached features."""
    model: HorizonNet = create_model(preset)
    model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    model.train()
    set_batchnorm_mode(model, "freeze")
    backbone = model.backbone
    config = model.config
    frames = torch.rand(batch * clip, 3, config.input_height, config.input_width) * 255

    def trunk(x: torch.Tensor) -> torch.Tensor:
        x = torch.nn.functional.relu6(backbone._bn0(backbone._conv_stem(x)))
        for block in backbone._blocks[: cut + 1]:
            x = block(x)
        return x

    with torch.no_grad():
        cached = trunk(model.normalize(frames))
    rest = list(backbone._blocks[cut + 1 :])
    params = [p for b in rest for p in b.parameters()]
    params += [p for m in (model.reduce, model.head) for p in m.parameters()]
    if model.lstm is not None:
        params += list(model.lstm.parameters())
    optimizer = torch.optim.AdamW(params, lr=1e-4)

    def bank() -> None:
        with torch.no_grad():
            trunk(model.normalize(frames))

    def cached_step() -> None:
        x = cached
        for block in rest:
            x = block(x)
        features = model.reduce(x)
        features = features.reshape(batch, clip, *features.shape[1:])
        state = model.initial_state(batch, config.input_height, config.input_width)
        outputs = []
        for t in range(clip):
            if model.lstm is not None:
                y, state = model.lstm.step(features[:, t], state)
            else:
                y = features[:, t]
            outputs.append(model.head(y.mean(dim=(2, 3))))
        loss = torch.stack(outputs).square().mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        optimizer.step()

    return {
        f"bank: trunk to block {cut}, no grad": bank,
        f"cached step from block {cut}": cached_step,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="tchl_effnet")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batch-sequences", type=int, default=2)
    parser.add_argument("--clip-length", type=int, default=8)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--freeze", type=int, nargs="*", default=[2, 7, 10, 14])
    parser.add_argument("--cache-cut", type=int, nargs="*", default=[10, 14])
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    frames = args.batch_sequences * args.clip_length
    options: dict[str, Callable[[], None]] = {}
    for block in args.freeze:
        options[f"train step, stem + blocks 0-{block} frozen"] = _make_step(
            args.preset, block, args.batch_sequences, args.clip_length
        )
    for cut in args.cache_cut:
        options.update(_make_cached(args.preset, cut, args.batch_sequences, args.clip_length))
    for fn in options.values():  # warm-up
        fn()
    times: dict[str, list[float]] = {name: [] for name in options}
    for _ in range(args.rounds):
        for name, fn in options.items():
            tic = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - tic)
    first = statistics.median(next(iter(times.values())))
    rows = []
    for name, values in times.items():
        median = statistics.median(values)
        rows.append(
            {
                "option": name,
                "ms_per_step": round(1000 * median, 1),
                "frames_per_s": round(frames / median, 2),
                "speedup_vs_first": round(first / median, 2),
            }
        )
        print(
            f"{name:45s} {1000 * median:8.1f} ms  {frames / median:7.1f} frames/s  "
            f"x{first / median:.2f}"
        )
    report = {
        "preset": args.preset,
        "threads": args.threads,
        "frames_per_step": frames,
        "rounds": args.rounds,
        "load_average": os.getloadavg(),
        "rows": rows,
    }
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
