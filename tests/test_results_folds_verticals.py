"""docs/results/folds/verticals.py end to end: on drawn frames of a rolled camera the edges agree
with the labels and disagree with a level camera by the roll (the measurement itself is
horizon.edges's, tested in test_edges.py)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import cv2
import numpy as np
import pytest

from horizon.data.labels import FrameLabel, write_labels
from horizon.geometry import Intrinsics, Pose, horizon_from_pose

K = Intrinsics(300.0, 300.0, 330.0, 110.0)
WIDTH, HEIGHT = 640, 240
TRUE = Pose(3.0, 2.0)


@pytest.fixture(scope="module")
def verticals(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("docs/results/folds/verticals.py")


def scene(pose: Pose, count: int = 40, seed: int = 0) -> np.ndarray:
    """Bright 70-px segments at random places, each along the line to the camera's zenith."""
    rng = np.random.default_rng(seed)
    v = K.matrix() @ pose.up()
    image = np.zeros((HEIGHT, WIDTH), dtype=np.uint8)
    for _ in range(count):
        mid = rng.uniform([40, 40], [WIDTH - 40, HEIGHT - 40])
        d = v[:2] - mid * v[2]
        d = 35.0 * d / np.linalg.norm(d)
        a, b = np.round(mid - d).astype(int), np.round(mid + d).astype(int)
        cv2.line(image, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 255, 3)
    return image


def test_agreement_end_to_end(verticals: ModuleType, tmp_path: Path) -> None:
    folder = tmp_path / "drive"
    folder.mkdir()
    labels = []
    for t in range(3):
        cv2.imwrite(str(folder / f"{t}.png"), scene(TRUE, seed=t))
        labels.append(
            FrameLabel.from_geometry(
                f"{t}.png",
                horizon_from_pose(TRUE, K, WIDTH, HEIGHT),
                K,
                -TRUE.up(),
                sequence="drive",
                frame=t,
                source="drawn",
            )
        )
    write_labels(folder, labels)
    rows = verticals.agreement([tmp_path], window_deg=6.0, min_length=15.0)
    cells = [c.strip() for c in rows[-1].strip("|").split("|")]
    assert cells[0] == "drive" and cells[1] == "3 of 3"
    assert abs(float(cells[2])) < 0.2
    assert abs(abs(float(cells[4])) - TRUE.roll_deg) < 0.5
    assert float(cells[5]) == pytest.approx(TRUE.roll_deg, abs=1e-6)
