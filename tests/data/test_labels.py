"""The label format round-trips and reports malformed files by name."""

from __future__ import annotations

from pathlib import Path

import pytest

from horizon.data.labels import (
    DatasetError,
    FrameLabel,
    building_dataset,
    find_sequences,
    read_labels,
    write_labels,
)
from horizon.geometry import Horizon, Intrinsics


def _label(frame: int) -> FrameLabel:
    return FrameLabel.from_geometry(
        image=f"{frame:06d}.png",
        horizon=Horizon(625, 190, 95.0 + frame, 90.0),
        intrinsics=Intrinsics(360.0, 360.0, 305.0, 88.0),
        gravity=[0.0, 2.0, 0.1],
        sequence="seq",
        frame=frame,
        source="test",
        timestamp=0.1 * frame,
    )


def test_round_trip(tmp_path: Path) -> None:
    labels = [_label(i) for i in range(3)]
    write_labels(tmp_path / "seq", labels)
    again = read_labels(tmp_path / "seq")
    assert again == labels
    assert again[1].horizon.y_left == 96.0
    assert abs(sum(v * v for v in again[0].gravity) - 1.0) < 1e-12
    assert find_sequences(tmp_path) == [tmp_path / "seq"]


def test_malformed_line_names_the_file(tmp_path: Path) -> None:
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "labels.jsonl").write_text('{"image": "a.png", "width": 10}\n')
    with pytest.raises(DatasetError, match=r"labels.jsonl:1: malformed label"):
        read_labels(folder)
    (folder / "labels.jsonl").write_text("not json\n")
    with pytest.raises(DatasetError, match="not JSON"):
        read_labels(folder)


def test_missing_dataset(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no sequence folders"):
        find_sequences(tmp_path)


def test_building_dataset_replaces_the_target_only_when_the_block_succeeds(tmp_path: Path) -> None:
    out = tmp_path / "nested" / "dataset"
    with building_dataset(out) as folder:
        (folder / "first.txt").write_text("1")
        assert not out.exists()  # nothing is visible before the block ends
    assert [p.name for p in out.iterdir()] == ["first.txt"]

    with pytest.raises(KeyboardInterrupt), building_dataset(out) as folder:
        (folder / "second.txt").write_text("2")
        raise KeyboardInterrupt
    assert [p.name for p in out.iterdir()] == ["first.txt"]  # the old dataset is intact
    assert [p.name for p in out.parent.iterdir()] == ["dataset"]  # and no temporary is left

    with building_dataset(out) as folder:
        (folder / "third.txt").write_text("3")
    assert [p.name for p in out.iterdir()] == ["third.txt"]
    assert [p.name for p in out.parent.iterdir()] == ["dataset"]
