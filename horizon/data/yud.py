"""York Urban Database (Denis, Elder, Estrada, ECCV 2008) in the label format.

Each image becomes its own one-frame sequence (source ``yud``). Ground truth: the zenith vanishing
direction, the column of ``vp`` with the largest ``|y|``. The database's directions use a camera frame
with **y up**; flipping y gives the camera frame of :mod:`horizon.geometry`, where ``K d`` projects a
direction onto its vanishing point and the horizon is ``h = K^-T up``.

The principal point and segment endpoints are used exactly as the database gives them (no half-pixel
shift); both share one pixel convention, so the labels agree with the image content.
"""

from __future__ import annotations

import argparse
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from horizon.data.labels import DatasetError, FrameLabel, building_dataset, write_labels
from horizon.geometry import Intrinsics, horizon_from_up

FloatArray = npt.NDArray[np.float64]

SPLITS = ("train", "test", "all")
_FLIP_Y = np.diag([1.0, -1.0, 1.0])


def _loadmat(path: Path) -> dict[str, npt.NDArray[np.generic]]:
    import scipy.io

    if not path.is_file():
        raise DatasetError(f"{path}: missing York Urban file")
    try:
        return dict(scipy.io.loadmat(str(path)))
    except (ValueError, OSError) as exc:
        raise DatasetError(f"{path}: cannot read MATLAB file ({exc})") from exc


def _field(
    mat: dict[str, npt.NDArray[np.generic]], key: str, path: Path
) -> npt.NDArray[np.generic]:
    if key not in mat:
        raise DatasetError(
            f"{path}: no variable {key!r} (has {sorted(k for k in mat if not k.startswith('__'))})"
        )
    return mat[key]


def camera_intrinsics(root: Path) -> Intrinsics:
    """K from ``cameraParameters.mat`` (focal in mm / pixel size in mm; principal point in pixels)."""
    path = root / "cameraParameters.mat"
    mat = _loadmat(path)
    focal_mm = float(np.asarray(_field(mat, "focal", path)).ravel()[0])
    pixel_mm = float(np.asarray(_field(mat, "pixelSize", path)).ravel()[0])
    pp = np.asarray(_field(mat, "pp", path), dtype=np.float64).ravel()
    f = focal_mm / pixel_mm
    return Intrinsics(f, f, float(pp[0]), float(pp[1]))


def image_names(root: Path) -> list[str]:
    """The 102 image names in database order (``Manhattan_Image_DB_Names.mat``)."""
    path = root / "Manhattan_Image_DB_Names.mat"
    names = _field(_loadmat(path), "Manhattan_Image_DB_Names", path)
    return [str(np.asarray(item).ravel()[0]).rstrip("\\/") for item in np.asarray(names).ravel()]


def split_names(root: Path, split: str) -> list[str]:
    """Names of the official 51/51 split (``ECCV_TrainingAndTestImageNumbers.mat``, 1-based)."""
    if split not in SPLITS:
        raise DatasetError(f"unknown York Urban split {split!r} (expected one of {SPLITS})")
    names = image_names(root)
    if split == "all":
        return names
    path = root / "ECCV_TrainingAndTestImageNumbers.mat"
    key = "trainingSetIndex" if split == "train" else "testSetIndex"
    indices = np.asarray(_field(_loadmat(path), key, path)).astype(int).ravel()
    if indices.min() < 1 or indices.max() > len(names):
        raise DatasetError(f"{path}: {key} indexes outside the {len(names)} names")
    return [names[i - 1] for i in indices]


def vanishing_directions(root: Path, name: str) -> FloatArray:
    """3x3 unit directions (one per column) in the y-down camera frame."""
    path = root / name / f"{name}GroundTruthVP_CamParams.mat"
    vp = np.asarray(_field(_loadmat(path), "vp", path), dtype=np.float64)
    if vp.shape != (3, 3):
        raise DatasetError(f"{path}: vp must be 3x3, got {vp.shape}")
    return _FLIP_Y @ vp


def zenith_index(directions: FloatArray) -> int:
    """Index of the column with the largest |y| (the vertical vanishing direction)."""
    return int(np.argmax(np.abs(directions[1])))


def up_vector(directions: FloatArray) -> FloatArray:
    """Unit up vector (y < 0 in the y-down camera frame) from the zenith direction."""
    z = directions[:, zenith_index(directions)]
    z = z / np.linalg.norm(z)
    return -z if z[1] > 0 else z


@dataclass(frozen=True)
class LabelledSegments:
    """Line segments of ``LinesAndVP.mat``: ``(N, 2, 2)`` endpoints in pixels and N labels (1-3)."""

    endpoints: FloatArray
    labels: npt.NDArray[np.int64]


def read_segments(root: Path, name: str) -> LabelledSegments:
    path = root / name / f"{name}LinesAndVP.mat"
    mat = _loadmat(path)
    lines = np.asarray(_field(mat, "lines", path), dtype=np.float64)
    labels = np.asarray(_field(mat, "vp_association", path)).astype(np.int64).ravel()
    if lines.shape != (2 * labels.size, 2):
        raise DatasetError(f"{path}: lines {lines.shape} do not match {labels.size} labels")
    return LabelledSegments(lines.reshape(-1, 2, 2), labels)


def frame_label(root: Path, name: str, intrinsics: Intrinsics, split: str) -> FrameLabel:
    image_path = root / name / f"{name}.jpg"
    image = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
    if image is None:
        raise DatasetError(f"{image_path}: missing or undecodable image")
    height, width = image.shape[:2]
    up = up_vector(vanishing_directions(root, name))
    horizon = horizon_from_up(up, intrinsics, width, height)
    return FrameLabel.from_geometry(
        image_path.name, horizon, intrinsics, -up, name, 0, "yud", extra={"split": split}
    )


def build(
    root: Path, out: Path, split: str = "all", log: Callable[[str], None] = print
) -> list[str]:
    """Write each image of ``split`` as a one-frame sequence ``out/NAME``; atomic (temp + rename).

    Returns:
        The names written.
    """
    intrinsics = camera_intrinsics(root)
    names = split_names(root, split)
    train = set(split_names(root, "train"))
    with building_dataset(out) as tmp:
        for name in names:
            label = frame_label(root, name, intrinsics, "train" if name in train else "test")
            folder = tmp / name
            folder.mkdir()
            shutil.copyfile(root / name / label.image, folder / label.image)
            write_labels(folder, [label])
    log(f"wrote {len(names)} York Urban images ({split}) to {out}")
    return names


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--root", type=Path, required=True, help="YorkUrbanDB folder")
    parser.add_argument("--out", type=Path, required=True, help="output dataset folder")
    parser.add_argument("--split", choices=SPLITS, default="all")


def run(args: argparse.Namespace) -> int:
    build(args.root, args.out, args.split)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="horizon data yud", description=__doc__)
    configure_parser(parser)
    return run(parser.parse_args(argv))
