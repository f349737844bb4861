"""KITTI odometry builder on the real sequences in ../shared/data/kitti_odometry (skipped when
absent), plus the JPEG raw drive 0013."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from data_frames import read_image

from horizon.data import kitti, kitti_odometry
from horizon.data.cli import main as data_main
from horizon.data.labels import DatasetError, read_labels
from horizon.geometry import Intrinsics, horizon_from_up


def _tree(src: Path, tmp_path: Path, frames: dict[str, list[int]]) -> Path:
    """A copy of the odometry layout made of links, with only ``frames`` of each sequence."""
    root = tmp_path / "odometry"
    for sequence, indices in frames.items():
        seq_src = src / "sequences" / sequence
        seq_dst = root / "sequences" / sequence
        seq_dst.mkdir(parents=True)
        (seq_dst / "calib.txt").symlink_to(seq_src / "calib.txt")
        for camera in (p for p in seq_src.iterdir() if p.name.startswith("image_")):
            (seq_dst / camera.name).mkdir()
            for i in indices:
                name = f"{i:06d}.jpg"
                (seq_dst / camera.name / name).symlink_to(camera / name)
    oxts = root / "oxts"
    oxts.mkdir()
    for drive in (src / "oxts").iterdir():
        (oxts / drive.name).mkdir()
        (oxts / drive.name / "timestamps.txt").symlink_to(drive / "timestamps.txt")
        (oxts / drive.name / "data").mkdir()
        for packet in (drive / "data").iterdir():
            (oxts / drive.name / "data" / packet.name).symlink_to(packet)
    return root


@pytest.mark.parametrize(
    ("sequence", "camera", "frame", "y_left", "y_right"),
    [("04", "image_2", 0, 190.55, 146.46), ("06", "image_0", 50, 181.78, 145.23)],
)
def test_ground_truth_matches_the_reference_values(
    kitti_odometry_root: Path,
    tmp_path: Path,
    sequence: str,
    camera: str,
    frame: int,
    y_left: float,
    y_right: float,
) -> None:
    root = _tree(kitti_odometry_root, tmp_path, {sequence: [frame]})
    out = tmp_path / "out"
    args = ["kitti-odometry", "--root", str(root), "--out", str(out), "--no-pad", "--scale", "1"]
    assert data_main(args) == 0
    (label,) = read_labels(out / f"odometry_{sequence}_{camera}")
    assert (label.width, label.height) == (1226, 370)
    assert label.y_left == pytest.approx(y_left, abs=0.5)
    assert label.y_right == pytest.approx(y_right, abs=0.5)
    assert label.extra["odometry_frame"] == frame and label.extra["camera"] == camera
    assert label.source == "kitti"
    image = read_image(out / f"odometry_{sequence}_{camera}" / label.image)
    assert image.shape == (370, 1226, 3)  # the grey camera too, as three channels


def test_conventions_match_the_raw_drive_builder(kitti_odometry_root: Path, tmp_path: Path) -> None:
    """Gravity is the unit down vector, K comes from P<camera>, the line is K^-T up, and the
    paper format pads and scales line, K and pixels exactly as for raw drives."""
    root = _tree(kitti_odometry_root, tmp_path, {"04": [0, 3]})
    out = tmp_path / "paper"
    written = kitti_odometry.build(root, out, log=lambda _: None)
    assert written == {"odometry_04_image_2": 2}
    labels = read_labels(out / "odometry_04_image_2")
    assert [lab.extra["kitti_frame"] for lab in labels] == [0, 3]
    assert [lab.frame for lab in labels] == [0, 1]
    calib = kitti.read_calibration_file(root / "sequences" / "04" / "calib.txt")
    k = Intrinsics.from_matrix(calib["P2"].reshape(3, 4)[:, :3])
    fmt = kitti.PaperFormat()
    left, top, right, bottom = fmt.padding(1226, 370)
    assert (left, top) == (12, 5)
    for label in labels:
        gravity = np.asarray(label.gravity)
        assert float(np.linalg.norm(gravity)) == pytest.approx(1.0)
        assert gravity[1] > 0.99  # down points to the image bottom on a near-level camera
        original = horizon_from_up(-gravity, k, 1226, 370)
        expected = original.pad(left, top, right, bottom).resize(625, 190)
        assert (label.width, label.height) == (625, 190)
        assert label.y_left == pytest.approx(expected.y_left, abs=1e-9)
        assert label.y_right == pytest.approx(expected.y_right, abs=1e-9)
        np.testing.assert_allclose(
            label.K, k.affine(1, 1, left, top).affine(0.5, 0.5, 0, 0).matrix(), atol=1e-9
        )
    assert labels[1].timestamp is not None and labels[0].timestamp is not None
    assert 0.25 < labels[1].timestamp - labels[0].timestamp < 0.35  # 3 frames at 10 Hz


def test_horizon_sits_above_the_principal_point_on_this_mount(
    kitti_odometry_root: Path, tmp_path: Path
) -> None:
    root = _tree(kitti_odometry_root, tmp_path, {"04": [0, 25, 50]})
    kitti_odometry.build(root, tmp_path / "out", kitti.PaperFormat(None, 1.0), log=lambda _: None)
    for label in read_labels(tmp_path / "out" / "odometry_04_image_2"):
        centre = (label.y_left + label.y_right) / 2
        assert centre < label.K[1][2] - 5  # the other mount: well above the principal point


def _fails(root: Path, out: Path, match: str) -> None:
    with pytest.raises(DatasetError, match=match):
        kitti_odometry.build(root, out, log=lambda _: None)
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]


def test_calibration_without_tr_is_a_named_error(kitti_odometry_root: Path, tmp_path: Path) -> None:
    root = _tree(kitti_odometry_root, tmp_path, {"04": [0]})
    calib = root / "sequences" / "04" / "calib.txt"
    lines = calib.read_text().splitlines()
    calib.unlink()
    calib.write_text("\n".join(line for line in lines if not line.startswith("Tr")) + "\n")
    _fails(root, tmp_path / "out", r"calib\.txt: no Tr")


def test_sequence_not_in_the_table_is_a_named_error(
    kitti_odometry_root: Path, tmp_path: Path
) -> None:
    root = _tree(kitti_odometry_root, tmp_path, {"04": [0]})
    (root / "sequences" / "04").rename(root / "sequences" / "11")
    _fails(root, tmp_path / "out", "sequence '11' is not in the odometry-to-raw table")


def test_missing_oxts_packet_is_a_named_error(kitti_odometry_root: Path, tmp_path: Path) -> None:
    root = _tree(kitti_odometry_root, tmp_path, {"04": [0, 1]})
    (root / "oxts" / "2011_09_30_drive_0016" / "data" / "0000000001.txt").unlink()
    _fails(root, tmp_path / "out", r"0000000001\.txt: OXTS packet missing")


def test_missing_oxts_folder_is_a_named_error(kitti_odometry_root: Path, tmp_path: Path) -> None:
    root = _tree(kitti_odometry_root, tmp_path, {"06": [0]})
    for packet in (root / "oxts" / "2011_09_30_drive_0020" / "data").iterdir():
        packet.unlink()
    (root / "oxts" / "2011_09_30_drive_0020" / "data").rmdir()
    _fails(root, tmp_path / "out", "OXTS folder missing for sequence 06")


def test_frames_outside_the_table_range_are_a_named_error(
    kitti_odometry_root: Path, tmp_path: Path
) -> None:
    root = _tree(kitti_odometry_root, tmp_path, {"04": [0]})
    camera = root / "sequences" / "04" / "image_2"
    (camera / "000271.jpg").symlink_to((camera / "000000.jpg").resolve())  # 04 has frames 0-270
    _fails(root, tmp_path / "out", "frames 271..271 lie outside sequence 04's range")


def test_the_table_is_the_devkit_one() -> None:
    table = kitti_odometry.ODOMETRY_DRIVES
    assert list(table) == [f"{i:02d}" for i in range(11)]
    assert table["04"].raw_name == "2011_09_30_drive_0016" and table["04"].n_frames == 271
    assert table["08"].first_frame == 1100 and table["08"].last_frame == 5170


def test_the_shipped_imu_calibration_is_the_dates_file(kitti_raw: Path) -> None:
    path = kitti_raw / "2011_09_26" / "calib_imu_to_velo.txt"
    r = kitti.read_calibration_file(path)["R"].reshape(3, 3)
    np.testing.assert_allclose(kitti_odometry.IMU_TO_VELO, r, atol=0)


def test_jpeg_raw_drive_builds_like_png(kitti_raw: Path, tmp_path: Path) -> None:
    """Drive 0013 ships JPEG frames: the raw builder reads them and matches the reference."""
    drive = kitti_raw / "2011_09_26" / "2011_09_26_drive_0013_sync"
    if not drive.is_dir():
        pytest.skip(f"real data not available: {drive} is absent")
    assert kitti.drive_frames(drive) == list(range(144))
    calibration = kitti.Calibration.from_folder(kitti_raw / "2011_09_26")
    horizon, _ = kitti.original_label(drive, calibration, 0, (1242, 375))
    assert horizon.y_left == pytest.approx(169.02, abs=0.5)
    assert horizon.y_right == pytest.approx(174.58, abs=0.5)
    raw = tmp_path / "raw" / "2011_09_26"
    raw.mkdir(parents=True)
    for name in kitti.CALIBRATION_FILES:
        (raw / name).symlink_to(kitti_raw / "2011_09_26" / name)
    link = raw / drive.name
    (link / "image_02" / "data").mkdir(parents=True)
    (link / "image_02" / "data" / "0000000000.jpg").symlink_to(
        drive / "image_02" / "data" / "0000000000.jpg"
    )
    (link / "oxts").symlink_to(drive / "oxts")
    written = kitti.build(tmp_path / "raw", tmp_path / "out", "val", log=lambda _: None)
    assert written == {"2011_09_26_drive_0013": 1}
    (label,) = read_labels(tmp_path / "out" / "2011_09_26_drive_0013")
    assert label.image == "0000000000.png" and (label.width, label.height) == (625, 190)


def test_one_frame_as_png_and_jpeg_is_an_error(tmp_path: Path) -> None:
    folder = tmp_path / "image_02" / "data"
    folder.mkdir(parents=True)
    (folder / "0000000000.png").write_bytes(b"")
    (folder / "0000000000.jpg").write_bytes(b"")
    with pytest.raises(DatasetError, match="frame 0 twice"):
        kitti.frame_images(folder)
