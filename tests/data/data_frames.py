"""Helpers for the data tests: small label-format datasets whose frames show their own horizon.

Each frame is bright above its horizon line and dark below it, with a one-pixel linear ramp across the
line, so the label can be measured back from the pixels of any warped, fitted or augmented frame.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from horizon.data.labels import FrameLabel, write_labels
from horizon.geometry import Horizon, Intrinsics, Pose, horizon_from_pose

WIDTH, HEIGHT = 320, 160
INTRINSICS = Intrinsics(220.0, 220.0, 150.0, 85.0)  # principal point off-centre on purpose


def horizon_image(horizon: Horizon, sky: int = 230, ground: int = 30) -> npt.NDArray[np.uint8]:
    """RGB image (uint8) bright above ``horizon`` and dark below, the edge exactly on the line."""
    ys, xs = np.mgrid[0 : int(horizon.height), 0 : int(horizon.width)] + 0.5
    # Signed vertical distance (pixels) below the line, then a 1-px ramp centred on it.
    below = ys - horizon.y_at(xs)
    weight = np.clip(below + 0.5, 0.0, 1.0)
    grey = sky + (ground - sky) * weight
    image = np.repeat(grey[..., None], 3, axis=2)
    image[..., 0] = np.clip(image[..., 0] * 0.9 + 10, 0, 255)  # not grey: colour ops must act
    return np.round(image).astype(np.uint8)


def _mean_brightness(value: int) -> float:
    return float((np.clip(value * 0.9 + 10, 0, 255) + 2 * value) / 3.0)


# Midpoint between the mean brightness of sky and ground in horizon_image's default colours.
EDGE_LEVEL = 0.5 * (_mean_brightness(230) + _mean_brightness(30))


def measure_edge(
    image: npt.NDArray[np.uint8],
    columns: npt.ArrayLike,
    level: float = EDGE_LEVEL,
    box: tuple[float, float, float, float] | None = None,
    near: npt.ArrayLike | None = None,
) -> npt.NDArray[np.float64]:
    """y (corner convention) where each column's brightness crosses ``level`` (sky to ground).

    With ``box`` (x0, y0, x1, y1), only rows inside it are searched (rotation borders excluded).
    With ``near`` (one y per column), the crossing closest to it is taken (fill edges ignored).
    """
    hints = None if near is None else np.asarray(near, dtype=np.float64)
    grey = image.astype(np.float64).mean(axis=2) if image.ndim == 3 else image.astype(np.float64)
    out = []
    for n, x in enumerate(np.asarray(columns, dtype=int)):
        first = 0 if box is None else int(np.ceil(box[1])) + 1
        last = grey.shape[0] if box is None else int(box[3]) - 1
        col = grey[first:last, x]
        sign = np.sign(col - level)
        crossings = np.nonzero(sign[:-1] != sign[1:])[0]
        if len(crossings) == 0:
            out.append(np.nan)
            continue
        target = np.median(crossings) if hints is None else hints[n] - first - 0.5
        i = int(crossings[np.argmin(np.abs(crossings - target))])
        frac = (level - col[i]) / (col[i + 1] - col[i])
        out.append(first + i + 0.5 + frac)
    return np.array(out)


def write_sequence(
    folder: Path, poses: list[Pose], name: str = "seq", source: str = "test"
) -> list[FrameLabel]:
    folder.mkdir(parents=True, exist_ok=True)
    labels = []
    for t, pose in enumerate(poses):
        horizon = horizon_from_pose(pose, INTRINSICS, WIDTH, HEIGHT)
        image = horizon_image(horizon)
        image_name = f"{t:04d}.png"
        cv2.imwrite(str(folder / image_name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        labels.append(
            FrameLabel.from_geometry(
                image_name, horizon, INTRINSICS, -pose.up(), name, t, source, timestamp=0.1 * t
            )
        )
    write_labels(folder, labels)
    return labels


def read_image(path: Path) -> npt.NDArray[np.uint8]:
    """An image file as OpenCV decodes it (BGR uint8); fails the test when it cannot be read."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise AssertionError(f"{path}: cannot read image")
    return np.asarray(image, dtype=np.uint8)


def recorded_motion(n: int = 40) -> np.ndarray:
    """Up vectors of a made-up recording: the camera rolls and pitches a few degrees."""
    poses = [Pose(2.0 * np.sin(k / 6.0), 1.5 * np.cos(k / 9.0) - 1.5) for k in range(n)]
    return np.stack([pose.up() for pose in poses])
