"""What is trained: preset overrides, BatchNorm modes, frozen parameters and per-group rates."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import torch

from horizon.models import HorizonNet
from horizon.models.convlstm import ConvLSTMCell
from horizon.training.errors import TrainingError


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


BATCHNORM_MODES = ("train", "freeze", "freeze-all")


def set_batchnorm_mode(model: HorizonNet, mode: str) -> None:
    """Put BatchNorm layers that must not update their statistics into eval mode.

    ``freeze``: every backbone BatchNorm uses its (ImageNet) running statistics; its affine weights
    still train unless frozen. Clips of consecutive frames make poor batch statistics, and a
    pretrained backbone's are better. ``freeze-all``: every BatchNorm, the new layers' too (the
    1x1 reduction's): with a batch of two clips, batch statistics normalise away what the clips'
    frames share (their mount, so their horizon) and differ from the running statistics used at
    inference; frozen at its initial statistics such a layer is a plain learned affine map.
    ``train``: normal BatchNorm. Either way, a BatchNorm whose parameters are frozen
    (``--freeze-prefix``) keeps its statistics too.
    """
    if mode not in BATCHNORM_MODES:
        raise TrainingError(f"--bn {mode!r}: expected one of {BATCHNORM_MODES}")
    for name, module in model.named_modules():
        if not isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
            continue
        frozen = module.weight is not None and not module.weight.requires_grad
        if frozen or mode == "freeze-all" or (mode == "freeze" and name.startswith("backbone.")):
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


def parameter_groups(
    model: torch.nn.Module, scales: Sequence[str], weight_decay: float
) -> list[dict[str, Any]]:
    """The trainable parameters in optimizer groups by ``--lr-scale PREFIX=FACTOR``.

    A parameter whose name starts with a prefix trains at FACTOR times the schedule's rate (the
    first matching prefix wins); the rest at 1x. Each group holds its ``lr_scale``, which the
    training step multiplies into the scheduled rate and a checkpoint's optimizer state keeps.

    Raises:
        TrainingError: a malformed entry, a factor that is not positive, or a prefix that matches
            no trainable parameter.
    """
    parsed: list[tuple[str, float]] = []
    for entry in scales:
        prefix, sep, text = entry.rpartition("=")
        try:
            factor = float(text)
        except ValueError:
            factor = float("nan")
        if not sep or not prefix or not 0 < factor < math.inf:
            raise TrainingError(
                f"--lr-scale {entry!r}: expected PREFIX=FACTOR with a positive FACTOR, "
                "e.g. lstm.=10"
            )
        parsed.append((prefix, factor))
    groups: dict[float, list[torch.nn.Parameter]] = {}
    matched = {prefix: 0 for prefix, _ in parsed}
    for name, parameter in model.named_parameters():
        if not parameter.requires_grad:
            continue
        factor = 1.0
        for prefix, scale in parsed:
            if name.startswith(prefix):
                factor = scale
                matched[prefix] += 1
                break
        groups.setdefault(factor, []).append(parameter)
    unmatched = [prefix for prefix, count in matched.items() if not count]
    if unmatched:
        raise TrainingError(f"--lr-scale {unmatched} matches no trainable parameter name")
    return [
        {"params": params, "lr_scale": factor, "weight_decay": weight_decay}
        for factor, params in sorted(groups.items())
    ]


# Config fields a checkpoint of another preset must share to start a network (--init-from): the
# trunk, the reduction and the head, and what the data pipeline feeds them.
SHARED_FIELDS = (
    "backbone", "input_width", "input_height", "fit", "reduce_channels", "head_hidden", "pool"
)  # fmt: skip
# What ``--init-from`` may change with ``--model-option``: how frames are fed, not the weights.
INPUT_SHAPE_FIELDS = ("input_width", "input_height", "fit")


def init_from_other_preset(source: HorizonNet, target: HorizonNet) -> list[str]:
    """Copy ``source``'s weights into a network of another preset that holds all of them.

    Every ``source`` tensor must land in ``target`` under the same name and shape (a memoryless
    twin into its temporal network: trunk, reduction and head); the rest of ``target`` (its
    ConvLSTMs) keeps its fresh initialisation, except that a fresh cell's output projection starts
    at zero, so the new part starts as close to a pass-through as its cell allows (exactly one
    for the naive residual ``Y = W*H + X``; ``tanh(X)`` for the proposed ``Y = tanh(Ŷ + X)``).

    Returns:
        The names of the fresh tensors.

    Raises:
        TrainingError: when the configs differ in a shared field or a weight has no place.
    """
    differs = [
        f"{field}={getattr(target.config, field)!r} (checkpoint: {getattr(source.config, field)!r})"
        for field in SHARED_FIELDS
        if getattr(target.config, field) != getattr(source.config, field)
    ]
    if differs:
        raise TrainingError(
            f"--init-from holds preset {source.config.name!r}, which does not share the trunk of "
            f"--preset {target.config.name!r}: {', '.join(differs)}"
        )
    weights = source.state_dict()
    places = target.state_dict()
    homeless = [
        key
        for key, value in weights.items()
        if key not in places or tuple(places[key].shape) != tuple(value.shape)
    ]
    if homeless:
        raise TrainingError(
            f"--init-from holds preset {source.config.name!r}, whose weights do not fit --preset "
            f"{target.config.name!r}: {', '.join(homeless[:4])}"
            + (f" and {len(homeless) - 4} more" if len(homeless) > 4 else "")
        )
    target.load_state_dict(weights, strict=False)
    fresh = [key for key in places if key not in weights]
    with torch.no_grad():
        for name, module in target.named_modules():
            fresh_cell = isinstance(module, ConvLSTMCell) and f"{name}.out_proj.weight" in fresh
            if fresh_cell and module.out_proj is not None:
                module.out_proj.weight.zero_()
    return fresh
