"""The 292 frames of ../shared/data/kitti_more, read as they are (skipped when absent).

Reference values: ../shared/data/README.md, "More KITTI frames" (original pixels, where the line
meets x = 0 and x = W).
"""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path

import pytest

from horizon.data import kitti
from horizon.data.cli import main as data_main
from horizon.data.labels import DatasetError, FrameLabel, read_labels


@pytest.fixture(scope="module")
def kitti_more(shared_data: Path) -> Path:
    root = shared_data / "kitti_more"
    if not root.is_dir():
        pytest.skip(f"real data not available: {root} is absent")
    return root


SCALE = 0.25  # small images keep the builds fast; a border's y scales by the height ratio


def _originals(tmp_path: Path, args: list[str]) -> Path:
    out = tmp_path / "out"
    assert data_main([*args, "--out", str(out), "--no-pad", "--scale", str(SCALE)]) == 0
    return out


def _original_borders(label: FrameLabel, width: int, height: int) -> tuple[float, float]:
    assert label.width == round(width * SCALE)
    ratio = height / label.height
    return label.y_left * ratio, label.y_right * ratio


@pytest.fixture(scope="module")
def raw_present(kitti_more: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _originals(
        tmp_path_factory.mktemp("raw"),
        ["kitti", "--raw", str(kitti_more / "raw"), "--split", "present"],
    )


@pytest.fixture(scope="module")
def odometry_more(kitti_more: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _originals(
        tmp_path_factory.mktemp("odometry"),
        ["kitti-odometry", "--root", str(kitti_more / "odometry")],
    )


def _count(out: Path) -> int:
    return sum(len(read_labels(folder)) for folder in out.iterdir())


@pytest.mark.parametrize(
    ("drive", "frame", "size", "y_left", "y_right"),
    [
        ("2011_09_28_drive_0106", 48, (1224, 370), 160.26, 170.68),
        ("2011_09_29_drive_0071", 153, (1238, 374), 179.73, 152.10),
        ("2011_09_26_drive_0101", 388, (1242, 375), 199.19, 150.29),
    ],
)
def test_raw_frames_match_the_reference_values(
    raw_present: Path,
    drive: str,
    frame: int,
    size: tuple[int, int],
    y_left: float,
    y_right: float,
) -> None:
    (label,) = [x for x in read_labels(raw_present / drive) if x.extra["kitti_frame"] == frame]
    assert _original_borders(label, *size) == pytest.approx((y_left, y_right), abs=0.5)


def test_present_builds_every_frame_of_every_drive(raw_present: Path) -> None:
    assert _count(raw_present) == 114
    dates = Counter(folder.name[:10] for folder in raw_present.iterdir())
    assert dates == {"2011_09_26": 36, "2011_09_28": 7, "2011_09_29": 3}


def test_the_split_table_alone_skips_some(kitti_more: Path, tmp_path: Path) -> None:
    out = _originals(tmp_path, ["kitti", "--raw", str(kitti_more / "raw"), "--split", "all"])
    assert _count(out) == 109  # drives outside the table and frames outside its ranges


@pytest.mark.parametrize(
    ("folder", "frame", "y_left", "y_right"),
    [
        ("odometry_08_image_2", 0, 187.01, 132.10),
        ("odometry_06_image_1", 50, 181.78, 145.23),
        ("odometry_10_image_3", 9, 216.56, 179.01),
    ],
)
def test_odometry_frames_match_the_reference_values(
    odometry_more: Path, folder: str, frame: int, y_left: float, y_right: float
) -> None:
    (label,) = [
        x for x in read_labels(odometry_more / folder) if x.extra["odometry_frame"] == frame
    ]
    assert _original_borders(label, 1226, 370) == pytest.approx((y_left, y_right), abs=0.5)


def test_odometry_builds_all_178_frames(odometry_more: Path) -> None:
    assert _count(odometry_more) == 178


def test_a_drive_under_another_dates_folder_is_refused(kitti_more: Path, tmp_path: Path) -> None:
    date = tmp_path / "raw" / "2011_09_28"
    shutil.copytree(kitti_more / "raw" / "2011_09_28", date)
    shutil.copytree(
        kitti_more / "raw" / "2011_09_29" / "2011_09_29_drive_0026_sync",
        date / "2011_09_29_drive_0026_sync",
    )
    with pytest.raises(DatasetError, match="under the folder of 2011_09_28"):
        kitti.build(tmp_path / "raw", tmp_path / "out", kitti.PRESENT, log=lambda _: None)
    assert not (tmp_path / "out").exists()


def test_a_root_without_drives_is_refused(tmp_path: Path) -> None:
    (tmp_path / "raw" / "2011_09_26").mkdir(parents=True)
    with pytest.raises(DatasetError, match="no DATE/DATE_drive_NNNN_sync folder"):
        kitti.build(tmp_path / "raw", tmp_path / "out", kitti.PRESENT, log=lambda _: None)
