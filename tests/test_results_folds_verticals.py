"""docs/results/folds/verticals.py end to end: on drawn frames of a rolled camera the edges agree
with the labels and disagree with a level camera by the roll (the measurement itself is
horizon.edges's, tested in test_edges.py, whose drawn data set this reuses)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest
from test_edges import write_drawn_dataset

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
