"""docs/results/single_edges/measure.py end to end: frames of a rolled camera through the service's
one-image path, then turned by their verticals; the turn takes the roll out of the line (the two
borders' bias agree) whatever roll the model read, and every frame with bars is turned."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import cv2
import pytest
from service_models import vertical_scene

from horizon.data.labels import FrameLabel, write_labels
from horizon.geometry import Intrinsics, Pose, horizon_from_pose

TRUE = Pose(4.0, 0.0)  # level pitch: the verticals are parallel, so any focal length reads the roll
K = Intrinsics(300.0, 300.0, 319.5, 119.5)
WIDTH, HEIGHT = 640, 240


def write_rolled(root: Path, frames: int) -> Path:
    folder = root / "rolled"
    folder.mkdir(parents=True)
    labels = []
    for t in range(frames):
        rgb = vertical_scene(TRUE.up(), K.matrix(), WIDTH, HEIGHT, seed=t)
        cv2.imwrite(str(folder / f"{t:03d}.png"), rgb[:, :, ::-1])
        labels.append(
            FrameLabel.from_geometry(
                f"{t:03d}.png",
                horizon_from_pose(TRUE, K, WIDTH, HEIGHT),
                K,
                -TRUE.up(),
                sequence="rolled",
                frame=t,
                source="test",
            )
        )
    write_labels(folder, labels)
    return folder


def test_measure_turns_the_roll_out(
    load_script: Callable[[str], ModuleType],
    toy_models: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    measure = load_script("docs/results/single_edges/measure.py")
    folder = write_rolled(tmp_path, frames=3)
    assert measure.main(["--model", str(toy_models["stateless"]), "--data", str(folder)]) == 0
    row = capsys.readouterr().out.strip().splitlines()[-1]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[0] == str(folder) and cells[1] == "3" and cells[2] == "3"
    (raw_left, raw_right), (left, right) = (
        [float(v) for v in cell.split("/")] for cell in cells[5:7]
    )
    # the toy model's line is near level: the rolled truth leaves its borders far apart
    assert abs(raw_left - raw_right) > 100.0
    assert abs(left - right) < 10.0
