"""KITTI Horizon: the paper's dataset built from KITTI raw drives (OXTS + calibration ground truth).

Ground truth as ``../shared/data/README.md`` derives it (and Kluger's ``kitti_horizon`` tool):

1. OXTS fields 4-6 are roll, pitch, yaw (radians); the IMU's orientation in the OXTS world frame (x east,
   y north, z up) is ``R_imu = Rz(yaw) Ry(pitch) Rx(roll)``.
2. ``R_cam<-imu = R_rect_00 . R_velo->cam . R_imu->velo`` from the date's three calibration files.
3. ``up = R_cam<-imu . R_imu^T . [0, 0, 1]`` in the camera frame of :mod:`horizon.geometry`; gravity is
   ``-up``.
4. ``K = P_rect_02[:, :3]``; the horizon is ``h = K^-T up``.
5. The paper pads each frame (edge replication) to 1250x380, ``floor`` of half the padding on the
   left/top, and scales by 0.5 to 625x190, moving the line and K with the image.

A drive's frame list comes from the image files present (frame index = file name), so a partial drive
builds for the frames it has. Output: one sequence folder per split entry in the label format of
:mod:`horizon.data.labels`, written to a temporary folder and renamed into place.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from horizon.data.labels import DatasetError, FrameLabel, building_dataset, write_labels
from horizon.geometry import Horizon, Intrinsics, horizon_from_up

FloatArray = npt.NDArray[np.float64]

PAPER_PADDED_SIZE = (1250, 380)
PAPER_SCALE = 0.5
SPLITS = ("train", "val", "test", "all")
PRESENT = "present"  # every drive folder found under --raw, in or out of the split table
CALIBRATION_FILES = ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt")


@dataclass(frozen=True)
class SplitEntry:
    """One row of the KITTI Horizon split table: frames ``start .. start + n_frames - 1`` of a drive."""

    split: str
    date: str
    drive: str
    n_frames: int
    start_frame: int

    @property
    def folder_name(self) -> str:
        return f"{self.date}_drive_{self.drive}_sync"

    @property
    def sequence_name(self) -> str:
        base = f"{self.date}_drive_{self.drive}"
        return base if self.start_frame == 0 else f"{base}_from{self.start_frame:06d}"


def load_split(split: str = "all") -> list[SplitEntry]:
    """Rows of the paper's split table (``kitti_split.csv`` shipped with the package).

    Args:
        split: ``train``, ``val``, ``test`` or ``all`` (train + val + test).
    """
    if split not in SPLITS:
        raise DatasetError(f"unknown KITTI Horizon split {split!r} (expected one of {SPLITS})")
    text = resources.files("horizon.data").joinpath("kitti_split.csv").read_text()
    rows = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    entries = [
        SplitEntry(r["split"], r["date"], r["drive"], int(r["n_frames"]), int(r["start_frame"]))
        for r in csv.DictReader(rows)
    ]
    return [e for e in entries if split == "all" or e.split == split]


# -- calibration and OXTS -------------------------------------------------------------------------
def read_calibration_file(path: Path) -> dict[str, FloatArray]:
    """``key: v v v`` lines as float arrays (non-numeric values such as ``calib_time`` skipped)."""
    if not path.is_file():
        raise DatasetError(f"{path}: calibration file missing (KITTI raw ships it with each date)")
    out: dict[str, FloatArray] = {}
    for line in path.read_text().splitlines():
        key, sep, value = line.partition(":")
        if not sep:
            continue
        try:
            out[key.strip()] = np.array([float(v) for v in value.split()], dtype=np.float64)
        except ValueError:
            continue
    return out


def _matrix(
    calib: dict[str, FloatArray], key: str, shape: tuple[int, int], path: Path
) -> FloatArray:
    values = calib.get(key)
    if values is None or values.size != shape[0] * shape[1]:
        got = "missing" if values is None else f"{values.size} values"
        raise DatasetError(f"{path}: {key} must have {shape[0] * shape[1]} values ({got})")
    return values.reshape(shape)


@dataclass(frozen=True)
class Calibration:
    """The parts of a date's calibration the horizon needs."""

    cam_from_imu: FloatArray  # 3x3 rotation: rectified camera 0/2 frame <- IMU frame
    K: FloatArray  # 3x3 intrinsics of camera 2 (rectified)
    image_size: tuple[int, int]  # (width, height) of the rectified images

    @classmethod
    def from_folder(cls, date_dir: Path) -> Calibration:
        """Read ``calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt``, ``calib_imu_to_velo.txt``."""
        paths = [date_dir / name for name in CALIBRATION_FILES]
        cam, velo, imu = (read_calibration_file(p) for p in paths)
        r_rect = _matrix(cam, "R_rect_00", (3, 3), paths[0])
        p_rect = _matrix(cam, "P_rect_02", (3, 4), paths[0])
        size = _matrix(cam, "S_rect_02", (1, 2), paths[0]).reshape(2)
        r_velo = _matrix(velo, "R", (3, 3), paths[1])
        r_imu = _matrix(imu, "R", (3, 3), paths[2])
        return cls(r_rect @ r_velo @ r_imu, p_rect[:, :3].copy(), (int(size[0]), int(size[1])))


def _rotation_x(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)


def _rotation_y(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


def _rotation_z(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


def read_oxts_orientation(path: Path) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians from one OXTS packet file (fields 4-6 of 30)."""
    if not path.is_file():
        raise DatasetError(f"{path}: OXTS packet missing for this image")
    fields = path.read_text().split()
    try:
        values = [float(v) for v in fields]
    except ValueError as exc:
        raise DatasetError(f"{path}: malformed OXTS line ({exc})") from exc
    if len(values) < 6 or not all(math.isfinite(v) for v in values[3:6]):
        raise DatasetError(
            f"{path}: malformed OXTS line (expected 30 numbers with finite roll/pitch/yaw, got {len(values)})"
        )
    return values[3], values[4], values[5]


def up_in_camera(calibration: Calibration, roll: float, pitch: float, yaw: float) -> FloatArray:
    """Unit up vector in the rectified camera frame for one OXTS orientation."""
    r_imu = _rotation_z(yaw) @ _rotation_y(pitch) @ _rotation_x(roll)
    up = calibration.cam_from_imu @ r_imu.T @ np.array([0.0, 0.0, 1.0])
    return np.asarray(up / np.linalg.norm(up), dtype=np.float64)


def read_timestamps(path: Path) -> list[float] | None:
    """Seconds since midnight for every line of a KITTI ``timestamps.txt`` (None when absent)."""
    if not path.is_file():
        return None
    out = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.strip()
        if not text:
            continue
        try:
            _day, clock = text.split(" ")
            whole, _, frac = clock.partition(".")
            t = dt.datetime.strptime(whole, "%H:%M:%S")
            out.append(t.hour * 3600 + t.minute * 60 + t.second + float("0." + (frac or "0")))
        except ValueError as exc:
            raise DatasetError(f"{path}:{number}: malformed timestamp {text!r}") from exc
    return out


# -- one drive ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PaperFormat:
    """Pad (edge mode) to ``padded_size`` with floor(half) on the left/top, then scale."""

    padded_size: tuple[int, int] | None = PAPER_PADDED_SIZE
    scale: float = PAPER_SCALE

    def padding(self, width: int, height: int) -> tuple[int, int, int, int]:
        """(left, top, right, bottom) pixels."""
        if self.padded_size is None:
            return 0, 0, 0, 0
        pw, ph = self.padded_size[0] - width, self.padded_size[1] - height
        if pw < 0 or ph < 0:
            raise DatasetError(
                f"image {width}x{height} is larger than the padded size {self.padded_size}"
            )
        return pw // 2, ph // 2, pw - pw // 2, ph - ph // 2

    def output_size(self, width: int, height: int) -> tuple[int, int]:
        left, top, right, bottom = self.padding(width, height)
        return (
            int(round((width + left + right) * self.scale)),
            int(round((height + top + bottom) * self.scale)),
        )

    def content_box(self, width: int, height: int) -> tuple[float, float, float, float] | None:
        """The original image's box in the output (None without padding): the label's ``valid``."""
        if self.padded_size is None:
            return None
        left, top, _, _ = self.padding(width, height)
        out_w, out_h = self.output_size(width, height)
        sx, sy = out_w / self.padded_size[0], out_h / self.padded_size[1]
        return (left * sx, top * sy, (left + width) * sx, (top + height) * sy)

    def transform(self, image: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
        height, width = image.shape[:2]
        left, top, right, bottom = self.padding(width, height)
        out = image
        if left or top or right or bottom:
            out = np.asarray(
                cv2.copyMakeBorder(out, top, bottom, left, right, cv2.BORDER_REPLICATE),
                dtype=np.uint8,
            )
        if self.scale != 1.0:
            size = self.output_size(width, height)
            interp = cv2.INTER_AREA if self.scale < 1.0 else cv2.INTER_LINEAR
            out = np.asarray(cv2.resize(out, size, interpolation=interp), dtype=np.uint8)
        return out

    def horizon(self, horizon: Horizon) -> Horizon:
        left, top, right, bottom = self.padding(int(horizon.width), int(horizon.height))
        padded = horizon.pad(left, top, right, bottom)
        width, height = self.output_size(int(horizon.width), int(horizon.height))
        return padded.resize(width, height)

    def intrinsics(self, intrinsics: Intrinsics, width: int, height: int) -> Intrinsics:
        left, top, _, _ = self.padding(width, height)
        padded_w, padded_h = (width, height) if self.padded_size is None else self.padded_size
        out_w, out_h = self.output_size(width, height)
        return intrinsics.affine(1.0, 1.0, left, top).affine(
            out_w / padded_w, out_h / padded_h, 0.0, 0.0
        )


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def frame_images(image_dir: Path, digits: int | None = None) -> dict[int, Path]:
    """``{frame index: image path}`` of the PNG or JPEG frames in ``image_dir`` (index = file stem).

    Args:
        image_dir: a camera folder.
        digits: when given, only stems of exactly this many digits count (raw drives: 10,
            odometry sequences: 6).

    Raises:
        DatasetError: when the folder is missing, holds no frames, or holds one frame twice (as
            PNG and JPEG).
    """
    if not image_dir.is_dir():
        raise DatasetError(f"{image_dir}: no camera image folder")
    frames: dict[int, Path] = {}
    for path in image_dir.iterdir():
        if path.suffix.lower() not in IMAGE_SUFFIXES or not path.stem.isdigit():
            continue
        if digits is not None and len(path.stem) != digits:
            continue
        index = int(path.stem)
        if index in frames:
            raise DatasetError(
                f"{image_dir}: frame {index} twice ({frames[index].name}, {path.name})"
            )
        frames[index] = path
    if not frames:
        raise DatasetError(f"{image_dir}: no PNG or JPEG frames")
    return dict(sorted(frames.items()))


def drive_up_vectors(drive_dir: Path) -> FloatArray:
    """``(N, 3)``: the camera-2 up vector at every OXTS packet of a raw drive, in frame order (the
    packets outlast the images in a partial copy; this reads them all). The date's calibration is
    read from the folder above ``drive_dir``.

    Raises:
        DatasetError: when the drive has no OXTS packets or its calibration is missing.
    """
    packets = sorted((drive_dir / "oxts" / "data").glob("*.txt"))
    if not packets:
        raise DatasetError(f"{drive_dir}: no OXTS packets in oxts/data")
    calibration = Calibration.from_folder(drive_dir.parent)
    return np.stack([up_in_camera(calibration, *read_oxts_orientation(p)) for p in packets])


def drive_frames(drive_dir: Path) -> list[int]:
    """Frame indices of the camera-2 images present (``image_02/data/NNNNNNNNNN.png`` or ``.jpg``)."""
    return list(frame_images(drive_dir / "image_02" / "data"))


def original_label(
    drive_dir: Path, calibration: Calibration, frame: int, image_size: tuple[int, int]
) -> tuple[Horizon, FloatArray]:
    """The horizon in the original rectified image and the up vector for one frame."""
    roll, pitch, yaw = read_oxts_orientation(drive_dir / "oxts" / "data" / f"{frame:010d}.txt")
    up = up_in_camera(calibration, roll, pitch, yaw)
    horizon = horizon_from_up(up, Intrinsics.from_matrix(calibration.K), *image_size)
    return horizon, up


@dataclass(frozen=True)
class SourceFrame:
    """One frame to write: its image, its OXTS packet and what the label records about it."""

    image: Path
    oxts: Path
    timestamp: float | None
    extra: dict[str, object]


def write_sequence(
    frames: Sequence[SourceFrame],
    calibration: Calibration,
    out_dir: Path,
    sequence: str,
    fmt: PaperFormat,
    progress: Callable[[str], None] | None = None,
) -> int:
    """Write frames (PNG, 3 channels: grey sources are replicated) and ``labels.jsonl``.

    Returns:
        The number of frames written.

    Raises:
        DatasetError: when an image cannot be decoded or written, or an OXTS packet is missing.
    """
    intrinsics = Intrinsics.from_matrix(calibration.K)
    out_dir.mkdir(parents=True, exist_ok=True)
    labels = []
    for index, frame in enumerate(frames):
        image = cv2.imread(str(frame.image), cv2.IMREAD_COLOR)
        if image is None:
            raise DatasetError(f"{frame.image}: cannot decode image")
        height, width = image.shape[:2]
        roll, pitch, yaw = read_oxts_orientation(frame.oxts)
        up = up_in_camera(calibration, roll, pitch, yaw)
        horizon = horizon_from_up(up, intrinsics, width, height)
        out_image = fmt.transform(np.asarray(image, dtype=np.uint8))
        name = frame.image.stem + ".png"
        if not cv2.imwrite(str(out_dir / name), out_image):
            raise DatasetError(f"{out_dir / name}: cannot write image")
        labels.append(
            FrameLabel.from_geometry(
                name,
                fmt.horizon(horizon),
                fmt.intrinsics(intrinsics, width, height),
                -up,
                sequence,
                index,
                "kitti",
                timestamp=frame.timestamp,
                valid=fmt.content_box(width, height),
                extra=dict(frame.extra),
            )
        )
        if progress is not None and index % 50 == 0:
            progress(f"{sequence}: frame {index + 1}/{len(frames)}")
    write_labels(out_dir, labels)
    return len(labels)


def timestamp_of(timestamps: list[float] | None, path: Path, frame: int) -> float | None:
    """Line ``frame`` of a timestamps file read by :func:`read_timestamps` (None without one)."""
    if timestamps is None:
        return None
    if frame >= len(timestamps):
        raise DatasetError(f"{path}: has {len(timestamps)} lines, no timestamp for frame {frame}")
    return timestamps[frame]


def build_drive(
    drive_dir: Path,
    calibration: Calibration,
    out_dir: Path,
    sequence: str,
    fmt: PaperFormat,
    frame_range: tuple[int, int] | None = None,
    progress: Callable[[str], None] | None = None,
) -> int:
    """Write one drive's frames (PNG) and ``labels.jsonl`` into ``out_dir``. Returns the frame count."""
    images = frame_images(drive_dir / "image_02" / "data")
    if frame_range is not None:
        images = {f: p for f, p in images.items() if frame_range[0] <= f < frame_range[1]}
    if not images:
        return 0
    stamps_path = drive_dir / "oxts" / "timestamps.txt"
    timestamps = read_timestamps(stamps_path)
    frames = [
        SourceFrame(
            image,
            drive_dir / "oxts" / "data" / f"{frame:010d}.txt",
            timestamp_of(timestamps, stamps_path, frame),
            {"kitti_frame": frame, "drive": drive_dir.name},
        )
        for frame, image in images.items()
    ]
    return write_sequence(frames, calibration, out_dir, sequence, fmt, progress)


def _date_dir(raw: Path, date: str) -> Path:
    if raw.name == date and (raw / CALIBRATION_FILES[0]).exists():
        return raw
    return raw / date


@dataclass(frozen=True)
class DriveToBuild:
    """One sequence to write: a drive folder and the frames of it to take.

    ``frames`` is ``None`` for every frame present (``--split present``), else the half-open frame
    range of a split-table row. ``split`` is the drive's KITTI Horizon split, or ``"none"`` for a
    drive the table does not list.
    """

    split: str
    date: str
    drive: str
    sequence_name: str
    frames: tuple[int, int] | None

    @property
    def folder_name(self) -> str:
        return f"{self.date}_drive_{self.drive}_sync"

    @classmethod
    def from_entry(cls, entry: SplitEntry) -> DriveToBuild:
        stop = entry.start_frame + entry.n_frames
        return cls(
            entry.split, entry.date, entry.drive, entry.sequence_name, (entry.start_frame, stop)
        )


_DRIVE_FOLDER = re.compile(r"(\d{4}_\d{2}_\d{2})_drive_(\d{4})_sync")


def present_drives(raw: Path) -> list[DriveToBuild]:
    """Every ``DATE/DATE_drive_NNNN_sync`` folder under ``raw`` that holds camera-2 images.

    Each drive becomes one sequence of all its frames present, whether or not the KITTI Horizon
    table lists it (its split is recorded, ``"none"`` when unlisted).

    Args:
        raw: a KITTI raw root (``DATE/..._sync``) or one date folder.

    Raises:
        DatasetError: when a drive folder sits under another date's folder, or none is found.
    """
    splits = {(e.date, e.drive): e.split for e in load_split("all")}
    date_dirs = [raw] if (raw / CALIBRATION_FILES[0]).exists() else sorted(raw.iterdir())
    drives: list[DriveToBuild] = []
    for date_dir in date_dirs:
        if not date_dir.is_dir():
            continue
        for folder in sorted(date_dir.iterdir()):
            match = _DRIVE_FOLDER.fullmatch(folder.name)
            if match is None or not (folder / "image_02" / "data").is_dir():
                continue
            date, drive = match.groups()
            if date != date_dir.name:
                raise DatasetError(
                    f"{folder}: a drive of {date} under the folder of {date_dir.name}; "
                    "each date has its own calibration, so move it to its own date folder"
                )
            name = f"{date}_drive_{drive}"
            drives.append(DriveToBuild(splits.get((date, drive), "none"), date, drive, name, None))
    if not drives:
        raise DatasetError(f"{raw}: no DATE/DATE_drive_NNNN_sync folder with image_02/data")
    return drives


def build(
    raw: Path,
    out: Path,
    split: str = "all",
    fmt: PaperFormat | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, int]:
    """Build the KITTI Horizon dataset for every split entry (or every drive) present under ``raw``.

    Args:
        raw: KITTI raw root (holding ``DATE/DATE_drive_NNNN_sync``) or one date folder.
        out: output dataset folder; replaced atomically (a temporary sibling, then rename).
        split: which split entries to build, or ``present`` for every drive folder under ``raw``
            with all its frames (in or out of the split table and its frame ranges).
        fmt: padding and scale (default: the paper's 1250x380 pad, scale 0.5).
        log: where progress and skipped drives are reported.

    Returns:
        ``{sequence_name: n_frames}`` of what was written.

    Raises:
        DatasetError: when no drive of the split is present, or a file is missing or malformed.
    """
    fmt = fmt or PaperFormat()
    if split == PRESENT:
        present = present_drives(raw)
    else:
        entries = load_split(split)
        found = [e for e in entries if (_date_dir(raw, e.date) / e.folder_name).is_dir()]
        missing = [e for e in entries if e not in found]
        if missing:
            log(f"skipping {len(missing)} drive(s) of split {split!r} not under {raw}:")
            log("  " + " ".join(f"{e.date}/{e.drive}" for e in missing))
        if not found:
            raise DatasetError(
                f"{raw}: none of the {len(entries)} drives of split {split!r} are present"
            )
        present = [DriveToBuild.from_entry(e) for e in found]
    written: dict[str, int] = {}
    with building_dataset(out) as tmp:
        calibrations: dict[str, Calibration] = {}
        for entry in present:
            date_dir = _date_dir(raw, entry.date)
            if entry.date not in calibrations:
                calibrations[entry.date] = Calibration.from_folder(date_dir)
            n = build_drive(
                date_dir / entry.folder_name,
                calibrations[entry.date],
                tmp / entry.sequence_name,
                entry.sequence_name,
                fmt,
                entry.frames,
                log,
            )
            if n:
                written[entry.sequence_name] = n
                log(f"{entry.sequence_name}: {n} frames ({entry.split})")
    return written


def add_format_arguments(parser: argparse.ArgumentParser) -> None:
    """``--scale`` and ``--no-pad``, shared by every KITTI builder."""
    parser.add_argument("--scale", type=float, default=PAPER_SCALE, help="scale after padding")
    parser.add_argument(
        "--no-pad",
        action="store_true",
        help="do not pad to 1250x380 (use with --scale 1 for originals)",
    )


def format_from_args(args: argparse.Namespace) -> PaperFormat:
    """The :class:`PaperFormat` that ``--scale`` and ``--no-pad`` ask for.

    Raises:
        DatasetError: for a scale that is not positive.
    """
    if args.scale <= 0:
        raise DatasetError(f"--scale must be positive, got {args.scale}")
    return PaperFormat(None if args.no_pad else PAPER_PADDED_SIZE, float(args.scale))


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--raw", type=Path, required=True, help="KITTI raw root (DATE/..._sync)")
    parser.add_argument("--out", type=Path, required=True, help="output dataset folder")
    parser.add_argument(
        "--split",
        choices=(*SPLITS, PRESENT),
        default="all",
        help="KITTI Horizon split entries to build, or 'present': every drive folder, all frames",
    )
    add_format_arguments(parser)


def run(args: argparse.Namespace) -> int:
    written = build(args.raw, args.out, args.split, format_from_args(args))
    print(f"wrote {sum(written.values())} frames in {len(written)} sequence(s) to {args.out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="horizon data kitti", description=__doc__)
    configure_parser(parser)
    return run(parser.parse_args(argv))
