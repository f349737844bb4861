"""The model zoo: backbones, ConvLSTM cells, TCN, presets and checkpoints.

Public API::

    from horizon.models import create_model, ModelConfig, load_checkpoint, save_checkpoint, PRESETS

    model = create_model("tchl_effnet", hidden=64)      # a preset with overrides
    offset, slope, state = model(frames)                 # frames (B, S, 3, H, W), RGB in [0, 255]
    offset, slope, state = model.step(frame, state)      # frame (B, 3, H, W)
"""

from __future__ import annotations

from typing import Any

from horizon.models.checkpoint import load_checkpoint, save_checkpoint
from horizon.models.config import ModelConfig
from horizon.models.errors import ModelError
from horizon.models.networks import HorizonNet, build_model, moment_pooled
from horizon.models.presets import DEFAULT_PRESET, PRESETS
from horizon.models.tcn import receptive_field


def create_model(name: str, **overrides: Any) -> HorizonNet:
    """Build a preset by name, with some config fields overridden.

    Args:
        name: a key of :data:`PRESETS`.
        **overrides: :class:`ModelConfig` fields to change (e.g. ``init="random"``, ``hidden=64``,
            ``input_width=128``).

    Raises:
        ModelError: for an unknown preset, an unknown field, or unusable pretrained weights.
    """
    if name not in PRESETS:
        raise ModelError(f"unknown model preset {name!r}; choose one of {sorted(PRESETS)}")
    overrides.pop("name", None)
    return build_model(PRESETS[name].replace(**overrides))


__all__ = [
    "DEFAULT_PRESET",
    "PRESETS",
    "HorizonNet",
    "ModelConfig",
    "ModelError",
    "build_model",
    "create_model",
    "load_checkpoint",
    "moment_pooled",
    "receptive_field",
    "save_checkpoint",
]
