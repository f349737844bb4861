"""Tiny label-format datasets written into a temporary folder, for training/evaluation tests."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from horizon.data.labels import FrameLabel, write_labels
from horizon.geometry import Intrinsics, Pose, horizon_from_pose

WIDTH, HEIGHT = 96, 48


def write_tiny_dataset(
    root: Path,
    sequences: int = 2,
    frames: int = 12,
    seed: int = 0,
    level: bool = False,
    size: tuple[int, int] | None = None,
) -> Path:
    """``sequences`` folders of ``frames`` random RGB images (``size`` = width, height; default the
    module's ``WIDTH`` x ``HEIGHT`` when called) with smoothly varying horizons.

    Intrinsics: f = 80 px, principal point at the image centre. With ``level=True`` every frame has
    roll = pitch = 0, so the horizon is the line ``y = cy``.
    """
    rng = np.random.default_rng(seed)
    width, height = size or (WIDTH, HEIGHT)
    k = Intrinsics(80.0, 80.0, width / 2.0, height / 2.0)
    for s in range(sequences):
        folder = root / f"seq{s:02d}"
        folder.mkdir(parents=True, exist_ok=True)
        labels = []
        roll0, pitch0 = rng.uniform(-5, 5), rng.uniform(-4, 4)
        for t in range(frames):
            roll = 0.0 if level else roll0 + 0.3 * t
            pitch = 0.0 if level else pitch0 - 0.2 * t
            pose = Pose(roll, pitch)
            horizon = horizon_from_pose(pose, k, width, height)
            image = rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)
            name = f"{t:04d}.png"
            cv2.imwrite(str(folder / name), image)
            labels.append(
                FrameLabel.from_geometry(
                    name, horizon, k, -pose.up(), sequence=f"seq{s:02d}", frame=t, source="tiny"
                )
            )
        write_labels(folder, labels)
    return root
