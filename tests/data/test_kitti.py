"""KITTI Horizon builder on the real drives in ../shared/data/kitti_raw (skipped when absent)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from data_frames import read_image

from horizon.data import kitti
from horizon.data.cli import main as data_main
from horizon.data.labels import DatasetError, read_labels
from horizon.geometry import Intrinsics

DATE = "2011_09_26"


def _drive(raw: Path, drive: str) -> Path:
    return raw / DATE / f"{DATE}_drive_{drive}_sync"


@pytest.mark.parametrize(
    ("drive", "frame", "y_left", "y_right"),
    [
        ("0005", 0, 190.02, 167.43),
        ("0005", 49, 190.16, 159.56),
        ("0009", 0, 219.35, 134.78),
        ("0009", 50, 210.71, 142.46),
    ],
)
def test_ground_truth_matches_the_reference_values(
    kitti_raw: Path, drive: str, frame: int, y_left: float, y_right: float
) -> None:
    calibration = kitti.Calibration.from_folder(kitti_raw / DATE)
    horizon, up = kitti.original_label(_drive(kitti_raw, drive), calibration, frame, (1242, 375))
    assert horizon.y_left == pytest.approx(y_left, abs=0.5)
    assert horizon.y_right == pytest.approx(y_right, abs=0.5)
    assert float(np.linalg.norm(up)) == pytest.approx(1.0)
    assert up[1] < -0.99  # a near-level camera: up points to the image top


def test_drive_up_vectors_read_every_oxts_packet_as_the_labels_do(kitti_raw: Path) -> None:
    drive = _drive(kitti_raw, "0005")  # 154 packets, 50 images
    ups = kitti.drive_up_vectors(drive)
    assert ups.shape == (154, 3)
    calibration = kitti.Calibration.from_folder(kitti_raw / DATE)
    for frame in (0, 49, 153):
        _, up = kitti.original_label(drive, calibration, frame, (1242, 375))
        np.testing.assert_allclose(ups[frame], up, atol=1e-12)


def test_drive_up_vectors_without_packets_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no OXTS packets"):
        kitti.drive_up_vectors(tmp_path / "2011_09_26_drive_0001_sync")


def test_split_table() -> None:
    entries = kitti.load_split("all")
    assert len(entries) == 73
    assert {s: len(kitti.load_split(s)) for s in ("train", "val", "test")} == {
        "train": 48,
        "val": 13,
        "test": 12,
    }
    val = {(e.date, e.drive) for e in kitti.load_split("val")}
    assert {(DATE, "0005"), (DATE, "0009")} <= val
    parts = [e for e in entries if (e.date, e.drive) == ("2011_10_03", "0034")]
    assert sorted((e.split, e.start_frame) for e in parts) == [("test", 2332), ("val", 0)]
    with pytest.raises(DatasetError, match="split"):
        kitti.load_split("everything")


def _partial_raw(kitti_raw: Path, tmp_path: Path, frames: list[int]) -> Path:
    """A KITTI raw tree of links: drive 0005 with only ``frames`` of its images."""
    raw = tmp_path / "raw"
    date = raw / DATE
    date.mkdir(parents=True)
    for name in kitti.CALIBRATION_FILES:
        (date / name).symlink_to(kitti_raw / DATE / name)
    src, dst = _drive(kitti_raw, "0005"), _drive(raw, "0005")
    (dst / "image_02" / "data").mkdir(parents=True)
    (dst / "oxts" / "data").mkdir(parents=True)
    for frame in frames:
        name = f"{frame:010d}.png"
        (dst / "image_02" / "data" / name).symlink_to(src / "image_02" / "data" / name)
    for path in (src / "oxts" / "data").iterdir():
        (dst / "oxts" / "data" / path.name).symlink_to(path)
    (dst / "oxts" / "timestamps.txt").symlink_to(src / "oxts" / "timestamps.txt")
    return raw


def test_paper_format_moves_label_and_k_with_the_image(kitti_raw: Path, tmp_path: Path) -> None:
    raw = _partial_raw(kitti_raw, tmp_path, [0, 7, 49])
    messages: list[str] = []
    written = kitti.build(raw, tmp_path / "out", "val", log=messages.append)
    assert written == {f"{DATE}_drive_0005": 3}
    assert any("skipping 12 drive(s)" in m for m in messages)
    assert "2011_09_26/0009" in "\n".join(messages)  # the missing drives are listed
    labels = read_labels(tmp_path / "out" / f"{DATE}_drive_0005")
    assert [lab.extra["kitti_frame"] for lab in labels] == [0, 7, 49]
    assert [lab.frame for lab in labels] == [0, 1, 2]
    calibration = kitti.Calibration.from_folder(raw / DATE)
    k = Intrinsics.from_matrix(calibration.K)
    for label in labels:
        frame = label.extra["kitti_frame"]
        original, up = kitti.original_label(_drive(raw, "0005"), calibration, frame, (1242, 375))
        expected = original.pad(4, 2, 4, 3).resize(625, 190)
        assert (label.width, label.height) == (625, 190)
        assert label.valid == pytest.approx(
            (2.0, 1.0, 623.0, 188.5)
        )  # the edge padding is not real
        assert label.y_left == pytest.approx(expected.y_left, abs=1e-9)
        assert label.y_right == pytest.approx(expected.y_right, abs=1e-9)
        np.testing.assert_allclose(label.gravity, -up, atol=1e-12)
        np.testing.assert_allclose(
            label.K, k.affine(1, 1, 4, 2).affine(0.5, 0.5, 0, 0).matrix(), atol=1e-9
        )
        image = read_image(tmp_path / "out" / f"{DATE}_drive_0005" / label.image)
        assert image.shape == (190, 625, 3)
    assert labels[1].timestamp is not None and labels[0].timestamp is not None
    assert 0.6 < labels[1].timestamp - labels[0].timestamp < 0.8  # 7 frames at 10 Hz
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_original_size_option_keeps_the_frames(kitti_raw: Path, tmp_path: Path) -> None:
    raw = _partial_raw(kitti_raw, tmp_path, [0])
    out = tmp_path / "orig"
    args = ["kitti", "--raw", str(raw), "--out", str(out), "--split", "val", "--no-pad"]
    assert data_main([*args, "--scale", "1"]) == 0
    label = read_labels(out / f"{DATE}_drive_0005")[0]
    assert (label.width, label.height) == (1242, 375) and label.valid is None
    assert label.y_left == pytest.approx(190.02, abs=0.5)
    assert label.y_right == pytest.approx(167.43, abs=0.5)
    written = read_image(out / f"{DATE}_drive_0005" / label.image)
    source = read_image(_drive(kitti_raw, "0005") / "image_02" / "data" / "0000000000.png")
    assert np.array_equal(written, source)


def _assert_fails_cleanly(raw: Path, out: Path, match: str) -> None:
    with pytest.raises(DatasetError, match=match):
        kitti.build(raw, out, "val", log=lambda _: None)
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]


def test_missing_calibration_names_the_file(kitti_raw: Path, tmp_path: Path) -> None:
    raw = _partial_raw(kitti_raw, tmp_path, [0])
    (raw / DATE / "calib_velo_to_cam.txt").unlink()
    _assert_fails_cleanly(raw, tmp_path / "out", "calib_velo_to_cam.txt: calibration file missing")


def test_image_without_oxts_names_the_packet(kitti_raw: Path, tmp_path: Path) -> None:
    raw = _partial_raw(kitti_raw, tmp_path, [0, 1])
    (_drive(raw, "0005") / "oxts" / "data" / "0000000001.txt").unlink()
    _assert_fails_cleanly(raw, tmp_path / "out", r"0000000001\.txt: OXTS packet missing")


def test_malformed_oxts_line_names_the_file(kitti_raw: Path, tmp_path: Path) -> None:
    raw = _partial_raw(kitti_raw, tmp_path, [0])
    packet = _drive(raw, "0005") / "oxts" / "data" / "0000000000.txt"
    packet.unlink()
    packet.write_text("49.01 8.42 112.8 nan-ish\n")
    _assert_fails_cleanly(raw, tmp_path / "out", r"0000000000\.txt: malformed OXTS line")


def test_no_drive_present_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "raw").mkdir()
    with pytest.raises(DatasetError, match="none of the"):
        kitti.build(tmp_path / "raw", tmp_path / "out", "test", log=lambda _: None)


def test_rebuild_replaces_the_output(kitti_raw: Path, tmp_path: Path) -> None:
    raw = _partial_raw(kitti_raw, tmp_path, [0])
    out = tmp_path / "out"
    kitti.build(raw, out, "val", log=lambda _: None)
    (out / "stale.txt").write_text("old")
    kitti.build(raw, out, "val", log=lambda _: None)
    assert not (out / "stale.txt").exists()
    shutil.rmtree(out)
