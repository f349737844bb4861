"""KITTI odometry sequences as horizon datasets (OXTS of their raw drives + the odometry calibration).

The odometry benchmark's sequences are rectified raw drives (``ODOMETRY_DRIVES``, from the KITTI
odometry devkit): sequence frame ``i`` is raw frame ``first + i``, so its ground truth is the raw
drive's OXTS packet ``first + i``. The horizon follows :mod:`horizon.data.kitti` with the odometry
calibration (``../shared/data/README.md``):

1. ``calib.txt`` holds ``P0``..``P3`` (rectified projections of cameras 0-3) and ``Tr``, the 3x4
   transform from velodyne points into the **rectified** camera-0 frame (``R_rect_00`` included);
   every camera shares that rectified orientation.
2. ``R_cam<-imu = Tr[:, :3] . R_imu->velo``, with ``R_imu->velo`` the ``R`` of
   ``calib_imu_to_velo.txt`` (one file for every KITTI recording date; this module ships a copy).
3. ``up = R_cam<-imu . R_imu^T . [0, 0, 1]``, ``K = P<cam>[:, :3]``, ``h = K^-T up``.

Layout read (``--root DIR``)::

    DIR/sequences/NN/calib.txt
    DIR/sequences/NN/image_0|image_1|image_2|image_3/NNNNNN.png|jpg
    DIR/oxts/<raw drive>/data/NNNNNNNNNN.txt   (+ timestamps.txt)

Every camera folder present becomes one sequence (``odometry_NN_image_C``); grey cameras are read
as three channels. Output options and label format are those of ``horizon data kitti``.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from horizon.data.kitti import (
    Calibration,
    FloatArray,
    PaperFormat,
    SourceFrame,
    add_format_arguments,
    format_from_args,
    frame_images,
    read_calibration_file,
    read_timestamps,
    timestamp_of,
    write_sequence,
)
from horizon.data.labels import DatasetError, building_dataset


@dataclass(frozen=True)
class OdometryDrive:
    """The raw drive a sequence was cut from and its inclusive raw frame range."""

    sequence: str
    date: str
    drive: str
    first_frame: int
    last_frame: int

    @property
    def raw_name(self) -> str:
        return f"{self.date}_drive_{self.drive}"

    @property
    def n_frames(self) -> int:
        return self.last_frame - self.first_frame + 1


# The KITTI odometry devkit's table (readme.txt, "Mapping between KITTI raw and odometry").
ODOMETRY_DRIVES: dict[str, OdometryDrive] = {
    row[0]: OdometryDrive(*row)
    for row in (
        ("00", "2011_10_03", "0027", 0, 4540),
        ("01", "2011_10_03", "0042", 0, 1100),
        ("02", "2011_10_03", "0034", 0, 4660),
        ("03", "2011_09_26", "0067", 0, 800),
        ("04", "2011_09_30", "0016", 0, 270),
        ("05", "2011_09_30", "0018", 0, 2760),
        ("06", "2011_09_30", "0020", 0, 1100),
        ("07", "2011_09_30", "0027", 0, 1100),
        ("08", "2011_09_30", "0028", 1100, 5170),
        ("09", "2011_09_30", "0033", 0, 1590),
        ("10", "2011_09_30", "0034", 0, 1200),
    )
}

# ``R`` of ``calib_imu_to_velo.txt`` (IMU -> velodyne), the same in every KITTI date's calibration.
IMU_TO_VELO: FloatArray = np.array(
    [
        [9.999976e-01, 7.553071e-04, -2.035826e-03],
        [-7.854027e-04, 9.998898e-01, -1.482298e-02],
        [2.024406e-03, 1.482454e-02, 9.998881e-01],
    ],
    dtype=np.float64,
)
_CAMERA_FOLDER = re.compile(r"^image_([0-3])$")


def odometry_drive(sequence: str) -> OdometryDrive:
    """The table's row for a sequence name such as ``"04"``.

    Raises:
        DatasetError: when the sequence is not in the devkit's table (00-10).
    """
    if sequence not in ODOMETRY_DRIVES:
        raise DatasetError(
            f"sequence {sequence!r} is not in the odometry-to-raw table "
            f"(sequences {', '.join(ODOMETRY_DRIVES)} have ground-truth OXTS)"
        )
    return ODOMETRY_DRIVES[sequence]


def read_calibration(
    calib_path: Path, camera: int, image_size: tuple[int, int], imu_to_velo: FloatArray
) -> Calibration:
    """The odometry ``calib.txt`` as a :class:`~horizon.data.kitti.Calibration` for one camera.

    Raises:
        DatasetError: when ``Tr`` or ``P<camera>`` is missing or malformed.
    """
    calib = read_calibration_file(calib_path)
    if "Tr" not in calib:
        raise DatasetError(
            f"{calib_path}: no Tr (velodyne -> rectified camera 0) line; the ground truth needs it"
        )
    tr, projection = calib["Tr"], calib.get(f"P{camera}")
    if tr.size != 12:
        raise DatasetError(f"{calib_path}: Tr must have 12 values ({tr.size} values)")
    if projection is None or projection.size != 12:
        got = "missing" if projection is None else f"{projection.size} values"
        raise DatasetError(f"{calib_path}: P{camera} must have 12 values ({got})")
    cam_from_imu = tr.reshape(3, 4)[:, :3] @ imu_to_velo
    return Calibration(cam_from_imu, projection.reshape(3, 4)[:, :3].copy(), image_size)


def _image_size(path: Path) -> tuple[int, int]:
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DatasetError(f"{path}: cannot decode image")
    return int(image.shape[1]), int(image.shape[0])


def sequence_frames(root: Path, drive: OdometryDrive, camera_dir: Path) -> list[SourceFrame]:
    """The frames of one camera folder paired with their raw drive's OXTS packets.

    Raises:
        DatasetError: when a frame lies outside the table's range for the sequence or its OXTS
            folder is missing.
    """
    images = frame_images(camera_dir, digits=6)
    outside = [i for i in images if i >= drive.n_frames]
    if outside:
        raise DatasetError(
            f"{camera_dir}: frames {outside[0]}..{outside[-1]} lie outside sequence "
            f"{drive.sequence}'s range (raw {drive.raw_name} frames {drive.first_frame}-"
            f"{drive.last_frame}, so odometry frames 0-{drive.n_frames - 1})"
        )
    oxts_dir = root / "oxts" / drive.raw_name
    if not (oxts_dir / "data").is_dir():
        raise DatasetError(
            f"{oxts_dir / 'data'}: OXTS folder missing for sequence {drive.sequence} "
            f"(raw drive {drive.raw_name})"
        )
    stamps_path = oxts_dir / "timestamps.txt"
    timestamps = read_timestamps(stamps_path)
    frames = []
    for index, image in images.items():
        raw_frame = drive.first_frame + index
        frames.append(
            SourceFrame(
                image,
                oxts_dir / "data" / f"{raw_frame:010d}.txt",
                timestamp_of(timestamps, stamps_path, raw_frame),
                {
                    "kitti_frame": raw_frame,
                    "drive": f"{drive.raw_name}_sync",
                    "odometry_sequence": drive.sequence,
                    "odometry_frame": index,
                    "camera": camera_dir.name,
                },
            )
        )
    return frames


def build(
    root: Path,
    out: Path,
    fmt: PaperFormat | None = None,
    sequences: Sequence[str] | None = None,
    imu_to_velo: FloatArray | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, int]:
    """Build one sequence folder per (odometry sequence, camera folder) under ``root``.

    Args:
        root: the folder holding ``sequences/`` and ``oxts/``.
        out: output dataset folder; replaced atomically.
        fmt: padding and scale (default: the paper's 1250x380 pad, scale 0.5).
        sequences: only these sequence names (default: every folder under ``sequences/``).
        imu_to_velo: the IMU -> velodyne rotation (default: KITTI's, ``IMU_TO_VELO``).
        log: where progress is reported.

    Returns:
        ``{sequence_name: n_frames}`` of what was written.

    Raises:
        DatasetError: for a sequence not in the table, a calibration without ``Tr``, missing OXTS,
            frames outside the table's range, or no camera folder at all.
    """
    fmt = fmt or PaperFormat()
    imu_to_velo = IMU_TO_VELO if imu_to_velo is None else imu_to_velo
    seq_root = root / "sequences"
    if not seq_root.is_dir():
        raise DatasetError(f"{seq_root}: no sequences folder (expected sequences/NN/calib.txt)")
    names = sorted(p.name for p in seq_root.iterdir() if p.is_dir())
    if sequences is not None:
        missing = [s for s in sequences if s not in names]
        if missing:
            raise DatasetError(f"{seq_root}: sequence(s) {', '.join(missing)} not present")
        names = [n for n in names if n in sequences]
    written: dict[str, int] = {}
    with building_dataset(out) as tmp:
        for name in names:
            drive = odometry_drive(name)
            cameras = sorted(
                (int(m.group(1)), p)
                for p in (seq_root / name).iterdir()
                if p.is_dir() and (m := _CAMERA_FOLDER.match(p.name))
            )
            if not cameras:
                raise DatasetError(f"{seq_root / name}: no image_0..image_3 camera folder")
            for camera, camera_dir in cameras:
                frames = sequence_frames(root, drive, camera_dir)
                calibration = read_calibration(
                    seq_root / name / "calib.txt", camera, _image_size(frames[0].image), imu_to_velo
                )
                sequence = f"odometry_{name}_{camera_dir.name}"
                n = write_sequence(frames, calibration, tmp / sequence, sequence, fmt, log)
                written[sequence] = n
                log(f"{sequence}: {n} frames (raw {drive.raw_name}, camera {camera})")
    return written


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--root", type=Path, required=True, help="folder with sequences/NN/ and oxts/<raw drive>/"
    )
    parser.add_argument("--out", type=Path, required=True, help="output dataset folder")
    parser.add_argument("--sequences", nargs="*", default=None, help="only these (e.g. 04 06)")
    add_format_arguments(parser)


def run(args: argparse.Namespace) -> int:
    written = build(args.root, args.out, format_from_args(args), args.sequences)
    print(f"wrote {sum(written.values())} frames in {len(written)} sequence(s) to {args.out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="horizon data kitti-odometry", description=__doc__)
    configure_parser(parser)
    return run(parser.parse_args(argv))
