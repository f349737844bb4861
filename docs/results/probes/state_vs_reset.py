"""Does a temporal checkpoint's state matter? AUC on the stage-11 validation sets with the state
carried (as ``horizon train`` validates) and zeroed before every frame, plus the norms of the
ConvLSTM output projections (``naive_effnet``: zero at the start, so ~0 means the state passes
nothing). Session 11; earlier sessions ran an uncommitted version on the stage-9 sets.

    .venv/bin/python docs/results/probes/state_vs_reset.py CHECKPOINT.pt ...
"""

from __future__ import annotations

import sys
from typing import Any

import torch

from horizon.models import load_checkpoint
from horizon.training.validation import validate

SETS = [
    "data_cache/kitti/paper/2011_09_26_drive_0013",
    "data_cache/kitti0013_remount8_paper",
    "data_cache/odometry/paper/odometry_04_image_2",
    "data_cache/odometry04_remount12_paper",
]


class ZeroedState(torch.nn.Module):
    """The model run one frame at a time from a zero state."""

    def __init__(self, model: Any) -> None:
        super().__init__()
        self.model, self.config = model, model.config

    def forward(self, frames: torch.Tensor, state: Any = None) -> tuple[Any, Any, None]:
        out = [self.model(frames[:, i : i + 1], None) for i in range(frames.shape[1])]
        return torch.cat([o[0] for o in out], 1), torch.cat([o[1] for o in out], 1), None


def main(paths: list[str]) -> None:
    torch.set_num_threads(1)
    for path in paths:
        model, _ = load_checkpoint(path)
        carried, _ = validate(model, SETS, torch.device("cpu"))
        zeroed, _ = validate(ZeroedState(model), SETS, torch.device("cpu"))
        print(
            path,
            "carried",
            " ".join(f"{100 * carried[s]:.2f}" for s in SETS),
            "| zeroed",
            " ".join(f"{100 * zeroed[s]:.2f}" for s in SETS),
            flush=True,
        )
        for name, parameter in model.named_parameters():
            if "out_proj" in name:
                print(f"   {name} {float(parameter.detach().norm()):.4f}")


if __name__ == "__main__":
    main(sys.argv[1:])
