"""Ray casting for the synthetic driving videos: one ray per pixel from the exact camera.

Each frame is rendered in its local world frame (see :mod:`horizon.data.synth_camera`) by stages
that each draw one kind of surface into a shared :class:`~horizon.data.synth_rays.Canvas`, nearest
hit wins: the ground (:mod:`horizon.data.synth_ground`), roadside walls, boxes and tree crowns
(:mod:`horizon.data.synth_solids`), silhouettes at infinity and the sky, then fog
(:mod:`horizon.data.synth_sky`), and the vehicle's bonnet on top. The pixel rays come from
:class:`~horizon.data.synth_rays.PixelCamera`. Shading is linear RGB; :mod:`horizon.data.synth_post`
makes the photo.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from horizon.data.synth_camera import CameraTrack, rot_z
from horizon.data.synth_ground import UP, VERTICAL_CURVE_M, ground_hits, shade_ground
from horizon.data.synth_rays import GROUND, OBJECT, SILHOUETTE, SKY, WALL, Canvas, PixelCamera
from horizon.data.synth_scene import Scene
from horizon.data.synth_sky import apply_fog, draw_far_field
from horizon.data.synth_solids import OBJECT_RANGE_M, draw_objects, shade_wall

__all__ = [
    "GROUND",
    "OBJECT",
    "OBJECT_RANGE_M",
    "SILHOUETTE",
    "SKY",
    "VERTICAL_CURVE_M",
    "WALL",
    "RenderResult",
    "Renderer",
]

# float32 arrays by convention (numpy's type stubs lose the dtype through arithmetic).
F32 = npt.NDArray[Any]


@dataclass(frozen=True)
class RenderResult:
    """A rendered frame before the camera model.

    Attributes:
        rgb: (H, W, 3) float32 linear radiance.
        depth: (H, W) float32 ray distance in metres (inf for sky).
        classes: (H, W) uint8: SKY, GROUND, WALL, OBJECT or SILHOUETTE.
    """

    rgb: F32
    depth: F32
    classes: npt.NDArray[np.uint8]


class Renderer:
    """Renders the frames of one camera track through one scene (caches the pixel rays)."""

    def __init__(self, track: CameraTrack, scene: Scene) -> None:
        self.track = track
        self.scene = scene
        self.camera = PixelCamera(track)
        self._hood: npt.NDArray[np.bool_] | None = None
        if scene.hood is not None:
            xs, ys = self.camera.xs, self.camera.ys
            w, h = track.width, track.height
            top = (
                h * (1.0 - scene.hood.height_frac)
                + scene.hood.bulge_frac * h * ((xs - w / 2) / (w / 2)) ** 2
            )
            self._hood = ys[:, None] >= top[None, :]
            # Shading over the bonnet: brighter where it reflects the sky (towards its far edge).
            rel = np.clip((ys[:, None] - top[None, :]) / max(scene.hood.height_frac * h, 1.0), 0, 1)
            self._hood_shade = (1.0 - 0.6 * rel).astype(np.float32)[self._hood]

    def render(self, frame: int) -> RenderResult:
        """Ray-cast frame ``frame`` of the track (0-based)."""
        track, scene = self.track, self.scene
        road = track.roads[frame]
        rot = track.rotations[frame].astype(np.float32)
        # Sun in the local frame: turn the global direction by minus the road's heading.
        sun = rot_z(-road.heading) @ np.asarray(scene.lighting.sun_dir)
        view = self.camera.view(road, rot, track.position(frame), sun)
        h, w = view.df.shape
        rgb = np.zeros((h, w, 3), dtype=np.float32)
        classes = np.zeros((h, w), dtype=np.uint8)

        t_ground, g_d, g_l = ground_hits(view)
        depth = t_ground.copy()
        classes[np.isfinite(t_ground)] = GROUND
        canvas = Canvas(rgb, depth, classes)
        shade_ground(scene, self.camera.focal, rgb, t_ground, g_d, g_l, road, sun)

        for wall in scene.walls:
            shade_wall(scene, wall, canvas, view)
        if scene.boxes or scene.spheres:
            time = float(track.times[frame])
            draw_objects(scene, self.camera, time, canvas, view, g_d, g_l)
        draw_far_field(scene, canvas, view)
        apply_fog(scene, canvas)
        if self._hood is not None and scene.hood is not None:
            light = scene.lighting
            base = np.asarray(scene.hood.rgb, np.float32) * light.irradiance(UP, sun)
            sky = np.asarray(light.sky_horizon, np.float32) * 0.35
            rgb[self._hood] = base + self._hood_shade[:, None] * sky
            depth[self._hood] = 1.0
            classes[self._hood] = OBJECT
        return RenderResult(rgb, depth, classes)
