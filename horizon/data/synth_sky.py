"""The far field of a synthetic frame: silhouettes at infinity, the sky, and fog by distance.

Rays that hit nothing nearer than 800 m are tested against the sequence's silhouette layers
(:mod:`horizon.data.synth_far_field`: elevation profiles over the global azimuth, nearest layer
first); what they miss is sky: a gradient from horizon to zenith, the sun's disk and glow, clouds
on a plane above. Fog then blends everything by distance.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from horizon.data.synth_camera import RoadLocal
from horizon.data.synth_far_field import AZIMUTH_BINS
from horizon.data.synth_rays import F64, SILHOUETTE, SKY, Canvas, FrameView
from horizon.data.synth_scene import Scene
from horizon.data.synth_texture import lookup

# float32 arrays by convention (numpy's type stubs lose the dtype through arithmetic).
F32 = npt.NDArray[Any]


def draw_far_field(scene: Scene, canvas: Canvas, view: FrameView) -> None:
    """Silhouettes and sky on every pixel whose nearest hit so far is beyond 800 m."""
    rgb, depth, classes = canvas.rgb, canvas.depth, canvas.classes
    road, df, dl, dz, sun = view.road, view.df, view.dl, view.dz, view.sun
    far = depth > 800.0
    if not far.any():
        return
    idx = np.nonzero(far.ravel())[0]
    f, lft, z = df.ravel()[idx], dl.ravel()[idx], dz.ravel()[idx]
    elevation = np.arcsin(np.clip(z, -1.0, 1.0))
    azimuth = np.arctan2(lft, f) + np.float32(road.heading)
    bins = (
        np.mod(azimuth, np.float32(2 * math.pi)) * np.float32(AZIMUTH_BINS / (2 * math.pi))
    ).astype(np.int64) % AZIMUTH_BINS
    t_far = depth.ravel()[idx]
    color = rgb.reshape(-1, 3)[idx]
    cls = classes.ravel()[idx]
    for layer in sorted(scene.silhouettes, key=lambda s: s.distance_m):
        top = layer.elevation[bins]
        covered = (elevation < top) & (t_far > layer.distance_m)
        if not covered.any():
            continue
        below = np.clip((top[covered] - elevation[covered]) * 200.0, 0.0, 1.0)
        shade = np.asarray(layer.rgb, np.float32) * (0.8 + 0.2 * below)[:, None]
        color[covered] = shade
        t_far = np.where(covered, np.float32(layer.distance_m), t_far)
        cls[covered] = SILHOUETTE
    sky = ~np.isfinite(t_far)
    if sky.any():
        color[sky] = _sky(scene, f[sky], lft[sky], z[sky], elevation[sky], road, sun)
        cls[sky] = SKY
    rgb.reshape(-1, 3)[idx] = color
    depth.ravel()[idx] = t_far
    classes.ravel()[idx] = cls


def _sky(scene: Scene, f: F32, lft: F32, z: F32, elevation: F32, road: RoadLocal, sun: F64) -> F32:
    """Sky colour of the rays ``(f, lft, z)`` (local frame) at ``elevation`` (radians)."""
    light = scene.lighting
    horizon = np.asarray(light.sky_horizon, np.float32)
    zenith = np.asarray(light.sky_zenith, np.float32)
    mix = 1.0 - np.exp(-np.maximum(elevation, 0.0) * 3.0)
    color = horizon + mix[:, None] * (zenith - horizon)
    # Below the horizon with nothing hit (beyond a crest): distant haze.
    color = np.where((elevation < 0)[:, None], np.asarray(light.fog_rgb, np.float32) * 0.75, color)
    if light.sun_visible:
        cos_g = f * np.float32(sun[0]) + lft * np.float32(sun[1]) + z * np.float32(sun[2])
        glow = 0.5 * np.exp((cos_g - 1.0) * 30.0) + 0.15 * np.exp((cos_g - 1.0) * 4.0)
        disk = (cos_g > math.cos(math.radians(0.6))).astype(np.float32) * 20.0
        color = color + (glow + disk)[:, None] * np.asarray(light.sun_rgb, np.float32)
    if light.cloud_cover > 0:
        up = np.maximum(z, 0.02)
        cos_h, sin_h = np.float32(math.cos(road.heading)), np.float32(math.sin(road.heading))
        gx = (f * cos_h - lft * sin_h) / up
        gy = (f * sin_h + lft * cos_h) / up
        tex = lookup(scene.noise.clouds, gx * 40.0, gy * 40.0)
        density = np.clip((tex + 2.0 * light.cloud_cover - 1.0) * 0.8, 0.0, 1.0)
        density *= np.clip(z * 12.0, 0.0, 1.0)
        cloud_rgb = (
            np.asarray(light.ambient_rgb, np.float32) * 1.6
            + np.asarray(light.sun_rgb, np.float32) * 0.15
        )
        color = color + density[:, None] * (cloud_rgb - color)
    return np.asarray(color, dtype=np.float32)


def apply_fog(scene: Scene, canvas: Canvas) -> None:
    """Blend every pixel towards the fog colour by its distance (the sky keeps some of its own)."""
    rgb, depth, classes = canvas.rgb, canvas.depth, canvas.classes
    light = scene.lighting
    if light.fog_distance_m >= 1e8:
        return
    fog = np.asarray(light.fog_rgb, np.float32)
    dist = np.where(np.isfinite(depth), depth, np.float32(light.fog_distance_m * 3.0 + 2000.0))
    keep = np.exp(-dist / np.float32(light.fog_distance_m))
    sky_keep = np.float32(min(1.0, light.fog_distance_m / 400.0))
    keep = np.where(classes == SKY, np.maximum(keep, sky_keep), keep)
    rgb *= keep[..., None]
    rgb += (1.0 - keep)[..., None] * fog
