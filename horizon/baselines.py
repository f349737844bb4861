"""Non-learned horizon estimators to compare a model against (the rows of the paper's Table 1).

* :class:`TrainingMean`: the mean normalised ``(offset, slope)`` over the training labels, each label
  normalised in its own image (see :mod:`horizon.geometry`), applied to every test frame in that
  frame's own image. What a model that learned nothing but the label distribution would predict.
* :func:`mount_prior`: a level horizon through the principal point (the line ``y = cy``): what a
  fixed, level camera predicts. On KITTI it is strong because the cameras are mounted nearly level.
* :class:`VanishingPointBaseline`: the classical pipeline of ``lu-vp-detect`` (LSD segments, RANSAC
  over orthogonal vanishing-point triplets, spherical voting), made to run on OpenCV 5.

The VP baseline turns the three orthogonal vanishing directions into a horizon as follows. The
detector returns unit directions ``d_i`` in the camera frame of :mod:`horizon.geometry` (x right, y
down, z forward; it builds them as ``[x - cx, y - cy, f]``). The one closest to the image's vertical
axis (largest ``|d_y|``) is taken as the zenith ``z``; the horizon is ``h ~ K^-T z``. Because the
triplet is orthogonal, this is exactly the line through the other two (the "horizontal") vanishing
points. When no triplet can be found (a blank or texture-less image, fewer than two segments) it
falls back to the mount prior and counts the frame as a failure.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from horizon.data.labels import FrameLabel, iter_dataset
from horizon.geometry import GeometryError, Horizon, Intrinsics, horizon_from_up

FloatArray = npt.NDArray[np.float64]


class BaselineError(ValueError):
    """A baseline cannot be built from the given input (no labels, bad alpha, ...)."""


# -- training mean -------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrainingMean:
    """The mean normalised horizon of a training set.

    Attributes:
        offset: mean of ``(omega - H/2) / H`` over the training labels (each in its own image).
        slope: mean slope angle in radians (positive rising to the right).
        n_labels: how many labels the mean was taken over.
    """

    offset: float
    slope: float
    n_labels: int

    @classmethod
    def from_labels(cls, labels: Iterable[FrameLabel]) -> TrainingMean:
        offsets, slopes = [], []
        for label in labels:
            horizon = label.horizon
            offsets.append(horizon.offset)
            slopes.append(horizon.slope)
        if not offsets:
            raise BaselineError("cannot take a training mean over zero labels")
        return cls(float(np.mean(offsets)), float(np.mean(slopes)), len(offsets))

    @classmethod
    def from_folders(cls, folders: Sequence[str | os.PathLike[str]]) -> TrainingMean:
        """The mean over every label of every sequence below each folder."""
        labels: list[FrameLabel] = []
        for folder in folders:
            for _, sequence_labels in iter_dataset(folder):
                labels.extend(sequence_labels)
        return cls.from_labels(labels)

    def predict(self, width: float, height: float) -> Horizon:
        """The mean horizon in an image of the given size."""
        return Horizon.from_normalized(self.offset, self.slope, width, height)

    def to_dict(self) -> dict[str, Any]:
        return {"offset": self.offset, "slope": self.slope, "n_labels": self.n_labels}

    @classmethod
    def from_dict(cls, obj: dict[str, Any]) -> TrainingMean:
        return cls(float(obj["offset"]), float(obj["slope"]), int(obj.get("n_labels", 0)))


# -- mount prior ---------------------------------------------------------------------------------
def mount_prior(label: FrameLabel) -> Horizon:
    """A level horizon through the principal point of the label's camera: the line ``y = cy``."""
    cy = label.intrinsics.cy
    return Horizon(label.width, label.height, cy, cy)


# -- vanishing points ----------------------------------------------------------------------------
class VanishingPointError(RuntimeError):
    """The VP detector found no usable triplet in an image."""


def _vp_detector_class() -> type[Any]:
    """``lu_vp_detect.VPDetection`` with its line detection fixed for OpenCV 5 (built lazily)."""
    import cv2
    from lu_vp_detect import VPDetection

    class OpenCV5VPDetection(VPDetection):  # type: ignore[misc]
        """OpenCV 5's LSD returns ``(N, 4)`` (not ``(N, 1, 4)``) and ``None`` for no lines."""

        def _VPDetection__detect_lines(self, img: npt.NDArray[Any]) -> npt.NDArray[np.float32]:
            gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
            detected = cv2.createLineSegmentDetector(0).detect(gray)[0]
            if detected is None:
                lines = np.zeros((0, 4), dtype=np.float32)
            else:
                lines = np.asarray(detected, dtype=np.float32).reshape(-1, 4)
            dx = lines[:, 2] - lines[:, 0]
            dy = lines[:, 3] - lines[:, 1]
            lines = lines[np.sqrt(dx * dx + dy * dy) >= self._length_thresh]
            if lines.shape[0] < 2:
                raise VanishingPointError(
                    f"only {lines.shape[0]} line segment(s) of length >= {self._length_thresh} px"
                )
            self._VPDetection__lines = lines
            return np.asarray(lines, dtype=np.float32)

    return OpenCV5VPDetection


def zenith_from_vps(directions: npt.ArrayLike) -> FloatArray:
    """The vanishing direction closest to the image's vertical axis (largest ``|y|``), as a unit
    vector pointing *up* (``y < 0``) in the camera frame of :mod:`horizon.geometry`.

    Args:
        directions: ``(3, 3)`` one direction per row (the detector's ``find_vps`` output).
    """
    d = np.asarray(directions, dtype=np.float64).reshape(3, 3)
    norms = np.linalg.norm(d, axis=1)
    if not np.all(np.isfinite(d)) or np.any(norms == 0):
        raise VanishingPointError(f"degenerate vanishing directions {d.tolist()}")
    d = d / norms[:, None]
    zenith: FloatArray = d[int(np.argmax(np.abs(d[:, 1])))]
    return -zenith if zenith[1] > 0 else zenith


class VanishingPointBaseline:
    """Single-image horizon from ``lu-vp-detect``'s orthogonal vanishing points.

    Args:
        length_thresh_fraction: minimum segment length as a fraction of the image diagonal
            (the package's default is 30 px for its typical ~640x480 images: ~0.04).
        seed: RANSAC seed, so the baseline is reproducible.
    """

    def __init__(self, length_thresh_fraction: float = 0.04, seed: int = 0) -> None:
        self.length_thresh_fraction = length_thresh_fraction
        self.seed = seed
        self.failures = 0
        self.frames = 0

    def estimate(self, image_bgr: npt.NDArray[np.uint8], intrinsics: Intrinsics) -> Horizon:
        """The horizon of one BGR image (its own pixels), or raise :class:`VanishingPointError`."""
        height, width = image_bgr.shape[:2]
        diagonal = math.hypot(width, height)
        detector = _vp_detector_class()(
            length_thresh=max(10.0, self.length_thresh_fraction * diagonal),
            principal_point=np.array([intrinsics.cx, intrinsics.cy], dtype=np.float32),
            focal_length=0.5 * (intrinsics.fx + intrinsics.fy),
            seed=self.seed,
        )
        try:
            directions = detector.find_vps(image_bgr)
        except (ValueError, IndexError) as exc:  # the package's own failure modes
            raise VanishingPointError(f"lu-vp-detect failed: {exc}") from exc
        zenith = zenith_from_vps(directions)
        # The detector's directions use one focal length f for both axes; map through a K with
        # fx = fy = f so the zenith's pixel direction is what it voted for.
        f = 0.5 * (intrinsics.fx + intrinsics.fy)
        k = Intrinsics(f, f, intrinsics.cx, intrinsics.cy)
        try:
            return horizon_from_up(zenith, k, width, height)
        except GeometryError as exc:
            raise VanishingPointError(f"zenith {zenith.tolist()} gives no horizon: {exc}") from exc

    def predict(self, label: FrameLabel, sequence_dir: str | os.PathLike[str]) -> Horizon:
        """The horizon for one labelled frame, falling back to the mount prior on failure."""
        import cv2

        self.frames += 1
        path = Path(sequence_dir) / label.image
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise BaselineError(f"{path}: cannot read image")
        try:
            horizon = self.estimate(np.asarray(image, dtype=np.uint8), label.intrinsics)
        except VanishingPointError:
            self.failures += 1
            return mount_prior(label)
        if (horizon.width, horizon.height) != (label.width, label.height):
            horizon = horizon.resize(label.width, label.height)
        return horizon
