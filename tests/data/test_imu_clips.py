"""Stills become clips: ``imu:`` sources replay a recorded camera's motion after a mount error."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from data_frames import recorded_motion, write_sequence

from horizon.data import rotation
from horizon.data.datasets import ClipDataset, DataSpec, parse_spec, recorded_runs
from horizon.data.labels import DatasetError, read_labels, write_labels
from horizon.geometry import Pose


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))


def test_parse_spec_reads_the_imu_prefix() -> None:
    assert parse_spec("imu:data/kitti_more:2") == DataSpec(Path("data/kitti_more"), 2.0, imu=True)
    assert str(parse_spec("imu:data/x")) == "imu:data/x:1"
    assert parse_spec("imu:data/x").moves and not parse_spec("data/x").moves


def test_a_level_still_replays_exactly_the_recorded_steps(tmp_path: Path) -> None:
    write_sequence(tmp_path / "stills" / "a", [Pose(0.0, 0.0)], "a")
    motion = recorded_motion()
    ds = ClipDataset(
        [DataSpec(tmp_path / "stills", imu=True)],
        6,
        96,
        48,
        augment=False,
        motions=[motion],
        mount_deg=(0.0, 0.0, 0.0),
    )
    ups = ds[0]["up"].numpy().astype(np.float64)
    # A level camera's up is the recording's first up only if the recording starts level; the
    # replay is the recorded motion relative to the window's start, so compare the steps.
    starts = [
        s
        for s in range(len(motion) - 5)
        if all(
            abs(_angle_deg(ups[0], ups[t]) - _angle_deg(motion[s], motion[s + t])) < 1e-3
            for t in range(6)
        )
    ]
    assert starts, "the clip's motion is no window of the recording"
    moves = rotation.motion_rotations(motion[starts[0] : starts[0] + 6])
    np.testing.assert_allclose(ups, moves @ ups[0], atol=1e-5)
    assert _angle_deg(ups[0], Pose(0.0, 0.0).up()) < 1e-4  # no mount error asked for


def test_each_clip_has_one_fixed_mount_error_within_range(tmp_path: Path) -> None:
    write_sequence(tmp_path / "stills" / "a", [Pose(0.0, 0.0)], "a")
    still = np.tile(Pose(0.0, 0.0).up(), (20, 1))  # a recording that never moved
    ds = ClipDataset(
        [DataSpec(tmp_path / "stills", imu=True)],
        4,
        96,
        48,
        augment=False,
        clips_per_epoch=12,
        motions=[still],
        mount_deg=(5.0, 3.0, 0.0),
    )
    firsts = []
    for i in range(len(ds)):
        ups = ds[i]["up"].numpy().astype(np.float64)
        np.testing.assert_allclose(ups, np.tile(ups[0], (4, 1)), atol=1e-6)  # fixed in a clip
        assert _angle_deg(ups[0], Pose(0.0, 0.0).up()) <= np.hypot(5.0, 3.0) + 1e-3
        firsts.append(ups[0])
    assert len({tuple(np.round(u, 4)) for u in firsts}) > 6  # and drawn anew per clip


def test_an_imu_source_without_a_long_enough_motion_is_refused(tmp_path: Path) -> None:
    write_sequence(tmp_path / "stills" / "a", [Pose(0.0, 0.0)], "a")
    spec = DataSpec(tmp_path / "stills", imu=True)
    with pytest.raises(DatasetError, match="--motion-from"):
        ClipDataset([spec], 8, 96, 48)
    with pytest.raises(DatasetError, match="none long enough"):
        ClipDataset([spec], 8, 96, 48, motions=[recorded_motion(5)])


def _with_recorded_frames(folder: Path, frames: list[int]) -> None:
    labels = [
        dataclasses.replace(label, extra={"kitti_frame": frame})
        for label, frame in zip(read_labels(folder), frames, strict=True)
    ]
    write_labels(folder, labels)


def test_clips_never_span_a_gap_in_the_recording(tmp_path: Path) -> None:
    poses = [Pose(0.3 * t, 0.0) for t in range(6)]
    write_sequence(tmp_path / "drive" / "d", poses, "d")
    _with_recorded_frames(tmp_path / "drive" / "d", [5, 6, 7, 20, 21, 40])
    runs = recorded_runs(read_labels(tmp_path / "drive" / "d"))
    assert [len(run) for run in runs] == [3, 2, 1]
    plain = ClipDataset([DataSpec(tmp_path / "drive")], 3, 96, 48, augment=False)
    assert len(plain) == 1  # only frames 5-7 make a clip of three
    moving = ClipDataset(
        [DataSpec(tmp_path / "drive", imu=True)], 3, 96, 48, motions=[recorded_motion()]
    )
    assert len(moving) == 4  # frames 5-7 as video, 20, 21 and 40 as stills
