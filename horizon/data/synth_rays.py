"""The renderer's camera: one ray per pixel, a frame's view of the world, and what shading writes.

:class:`PixelCamera` holds the unit ray through every pixel centre (image coordinates of
:mod:`horizon.geometry`: a pixel's centre is at integer + 0.5) in camera axes, turns them into a
frame's local world axes (:class:`FrameView`: forward ``d``, left ``l``, up ``z``; see
:mod:`horizon.data.synth_camera`) and projects points back to the pixel rectangle they cover, so
objects are ray-tested only there. Every shading stage writes into one :class:`Canvas`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from horizon.data.synth_camera import CameraTrack, RoadLocal

# float32 arrays by convention (numpy's type stubs lose the dtype through arithmetic).
F32 = npt.NDArray[Any]
F64 = npt.NDArray[np.float64]

# What each pixel shows (RenderResult.classes).
SKY, GROUND, WALL, OBJECT, SILHOUETTE = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class FrameView:
    """One frame's rays and light in its local world frame.

    Attributes:
        road: the road's shape around the vehicle.
        cam: (3,) the camera's position (m).
        rot: (3, 3) float32 ``R_wc`` camera -> local world.
        df, dl, dz: (H, W) float32 forward, left and up components of each pixel's unit ray.
        sun: (3,) unit direction towards the sun in the local frame.
    """

    road: RoadLocal
    cam: F64
    rot: F32
    df: F32
    dl: F32
    dz: F32
    sun: F64


@dataclass(frozen=True)
class Canvas:
    """The buffers every shading stage writes in place.

    Attributes:
        rgb: (H, W, 3) float32 linear radiance.
        depth: (H, W) float32 ray distance in metres of the nearest hit so far (inf: nothing).
        classes: (H, W) uint8: SKY, GROUND, WALL, OBJECT or SILHOUETTE.
    """

    rgb: F32
    depth: F32
    classes: npt.NDArray[np.uint8]


class PixelCamera:
    """The unit ray through each pixel centre of a track's camera, in camera axes (float32)."""

    def __init__(self, track: CameraTrack) -> None:
        self.intrinsics = track.intrinsics
        self.width, self.height = track.width, track.height
        k_inv = np.linalg.inv(track.intrinsics.matrix())
        self.xs = np.arange(track.width, dtype=np.float64) + 0.5  # pixel centres
        self.ys = np.arange(track.height, dtype=np.float64) + 0.5
        gx, gy = np.meshgrid(self.xs, self.ys)
        rays = np.stack([gx, gy, np.ones_like(gx)], axis=-1) @ k_inv.T
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
        self.rays = rays.astype(np.float32)
        self.focal = float(track.intrinsics.fx)

    def view(self, road: RoadLocal, rot: F32, cam: F64, sun: F64) -> FrameView:
        """The rays turned into the local world frame by ``rot`` (``R_wc``, float32)."""
        return FrameView(
            road, cam, rot, self.rays @ rot[0], self.rays @ rot[1], self.rays @ rot[2], sun
        )

    def bounding_rect(self, corners: F64, cam: F64, rot: F32) -> tuple[int, int, int, int] | None:
        """Pixel rectangle ``(x0, x1, y0, y1)`` covering the projected points, or None if unseen.

        Args:
            corners: (N, 3) points in the local world frame (m).
            cam: (3,) the camera's position; rot: ``R_wc`` of the frame.
        """
        pc = (corners - cam) @ rot.astype(np.float64)  # camera coordinates
        front = pc[:, 2] > 0.05
        w, h = self.width, self.height
        if not front.any():
            return None
        if not front.all():
            return 0, w, 0, h
        k = self.intrinsics
        x = k.fx * pc[:, 0] / pc[:, 2] + k.cx
        y = k.fy * pc[:, 1] / pc[:, 2] + k.cy
        x0, x1 = max(int(math.floor(x.min())) - 1, 0), min(int(math.ceil(x.max())) + 1, w)
        y0, y1 = max(int(math.floor(y.min())) - 1, 0), min(int(math.ceil(y.max())) + 1, h)
        if x0 >= x1 or y0 >= y1:
            return None
        return x0, x1, y0, y1
