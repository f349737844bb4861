"""docs/results/folds/verticals.py end to end: on drawn frames of a rolled camera the edges agree
with the labels and disagree with a level camera by the roll (the measurement itself is
horizon.edges's, tested in test_edges.py, whose drawn data set this reuses)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest
from test_edges import write_drawn_dataset

from horizon.data.labels import read_labels
from horizon.geometry import Pose

TRUE = Pose(3.0, 2.0)


@pytest.fixture(scope="module")
def verticals(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("docs/results/folds/verticals.py")


def test_agreement_end_to_end(verticals: ModuleType, tmp_path: Path) -> None:
    root = write_drawn_dataset(tmp_path, TRUE, frames=3)
    rows = verticals.agreement([root], window_deg=6.0, min_length=15.0)
    cells = [c.strip() for c in rows[-1].strip("|").split("|")]
    assert cells[0] == "drawn" and cells[1] == "3 of 3"
    assert abs(float(cells[2])) < 0.2
    assert abs(abs(float(cells[4])) - TRUE.roll_deg) < 0.5
    assert float(cells[5]) == pytest.approx(TRUE.roll_deg, abs=1e-6)


@pytest.mark.parametrize("default_intrinsics", [False, True])
def test_refine_turns_a_level_line_to_the_drawn_roll(
    verticals: ModuleType, tmp_path: Path, default_intrinsics: bool
) -> None:
    root = write_drawn_dataset(tmp_path / "data", TRUE, frames=2)
    sequence = root / "drawn"
    rows = ["sequence,frame,true_y_left,true_y_right,level_y_left,level_y_right"]
    for label in read_labels(sequence):
        centre = 0.5 * (label.y_left + label.y_right)
        rows.append(
            f"drawn@{sequence},{label.frame},{label.y_left},{label.y_right},{centre},{centre}"
        )
    path = tmp_path / "run" / "per_frame.csv"
    path.parent.mkdir()
    path.write_text("\n".join(rows) + "\n")
    (row,) = verticals.refined_auc(
        path, ["level"], 6.0, 15.0, default_intrinsics=default_intrinsics
    )
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[:2] == ["run", "level"]
    before, after = float(cells[2]), float(cells[3])
    # a 3-degree roll leaves a level line's borders 0.05 of the height off; turned, the line is
    # the truth's to a fraction of a degree. At this 2-degree pitch the service's default focal
    # length (554 px against the label's 300) turns it as well (99.22 against 99.21): the case
    # shows the default-intrinsics path runs and turns, not which focal length it used.
    assert before < 85.0 and after > 95.0, (before, after)
