"""The ground of a synthetic frame: where each ray meets it, and its paint, texture and shadows.

The ground is the analytic surface ``z(d, l) = grade d + curve d^2 / 2 + bank l`` up to
``VERTICAL_CURVE_M`` ahead and the plane continuing its end slope beyond, both solved in closed form
per ray (local frame of :mod:`horizon.data.synth_camera`). It is shaded by region across the road
(asphalt with lane markings and tyre tracks, kerb, sidewalk or verge, terrain; see
:class:`horizon.data.synth_road.RoadStyle`) with noise textures faded by the pixel footprint, and
darkened where roadside walls block the sun.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from horizon.data.synth_camera import RoadLocal
from horizon.data.synth_rays import F64, FrameView
from horizon.data.synth_road import RoadStyle
from horizon.data.synth_scene import Scene
from horizon.data.synth_texture import TEXTURE_SIZE, lookup

# float32 arrays by convention (numpy's type stubs lose the dtype through arithmetic).
F32 = npt.NDArray[Any]

VERTICAL_CURVE_M = 250.0  # the road's vertical curve applies this far ahead; a plane beyond
FAR_M = np.float32(2e4)  # shading coordinates are clamped here (texture lookups stay in int32)
UP = np.array([0.0, 0.0, 1.0])  # the normal of level ground in the local frame


def ground_hits(view: FrameView) -> tuple[F32, F32, F32]:
    """Distance to the ground along each ray (inf: no hit) and the hit's (d, l)."""
    road, cam, df, dl, dz = view.road, view.cam, view.df, view.dl, view.dz
    h = np.float32(cam[2] - road.bank_slope * cam[1])  # camera height above the surface
    cl = np.float32(cam[1])
    g0, c, b = np.float32(road.grade), np.float32(road.curve), np.float32(road.bank_slope)
    with np.errstate(divide="ignore", invalid="ignore"):
        # Near part: a2 t^2 + B t - h = 0 with a2 = c/2 Df^2, B = g0 Df + b Dl - Dz; the smallest
        # positive root is 2h / (B + sqrt(B^2 + 4 a2 h)) whenever that denominator is positive.
        bq = g0 * df + b * dl - dz
        disc = bq * bq + (2.0 * h) * c * df * df
        root = np.sqrt(np.maximum(disc, 0.0))
        den = bq + root
        t1 = np.where((disc >= 0) & (den > 0), 2.0 * h / den, np.inf).astype(np.float32)
        near_ok = t1 * df <= VERTICAL_CURVE_M
        # Far part: the plane continuing the curve's end slope.
        gv = g0 + c * np.float32(VERTICAL_CURVE_M)
        num = h + c * np.float32(0.5 * VERTICAL_CURVE_M**2)
        den2 = gv * df + b * dl - dz
        t2 = num / den2
        far_ok = (t2 > 0) & (t2 * df > VERTICAL_CURVE_M)
    t = np.where(near_ok, t1, np.where(far_ok, t2, np.inf)).astype(np.float32)
    tc = np.minimum(t, FAR_M)
    return t, tc * df, cl + tc * dl


def ground_z(road: RoadLocal, d: F32, lat: F32) -> F32:
    """Height of the ground model at (d, l) in the local frame (same model as the ray solve)."""
    v = np.float32(VERTICAL_CURVE_M)
    g0, c = np.float32(road.grade), np.float32(road.curve)
    dd = np.minimum(d, v)
    near = g0 * dd + 0.5 * c * dd * dd
    beyond = np.maximum(d - v, 0.0) * (g0 + c * v)
    return np.asarray(near + beyond + np.float32(road.bank_slope) * lat, dtype=np.float32)


def shade_ground(
    scene: Scene, focal: float, rgb: F32, t: F32, d: F32, lat: F32, road: RoadLocal, sun: F64
) -> None:
    """Shade every pixel as ground (pixels that miss it are overwritten by the sky later).

    Args:
        scene: the sequence's scene; focal: the camera's focal length in pixels.
        rgb: (H, W, 3) written in place.
        t, d, lat: (H, W) ray distance to the ground and the hit's (d, l), from :func:`ground_hits`.
        road: the road around the vehicle; sun: unit direction towards the sun (local frame).
    """
    style = scene.road
    noise = scene.noise
    light = scene.lighting.irradiance(UP, sun)
    if not scene.options.markings:
        rgb[...] = np.asarray(style.terrain_rgb, np.float32) * light
        return
    tc = np.minimum(t, FAR_M)
    footprint = tc / np.float32(focal)  # metres per pixel across the ray
    a = np.float32(road.s) + d
    u = lat - np.float32(0.5 * road.kappa) * d * d
    a_mod = np.mod(a, np.float32(4096.0))  # keeps texture coordinates small and exact
    fade = np.clip(1.0 - footprint * 8.0, 0.0, 1.0)  # texel ~ 0.05 m: drop detail when aliased
    fade_mid = np.clip(1.0 - footprint * 0.6, 0.0, 1.0)
    grain = lookup(noise.grain, a_mod * 20.0, u * 20.0)
    if scene.photo_detail:
        grain = 0.5 * grain + 0.5 * lookup(scene.photo_detail[0], a_mod * 12.0, u * 12.0)
    grain *= fade
    patches = lookup(noise.patches, a_mod * 0.8, u * 0.8) * fade_mid
    big = lookup(noise.patches, a_mod * 0.05 + np.float32(TEXTURE_SIZE / 2), u * 0.05)
    # Region per pixel: 0 road, 1 kerb, 2 sidewalk/verge, 3 terrain; per-region albedo and
    # weights of the three noise layers.
    r = np.abs(u)
    half = style.half_width
    kerb_out = style.paved_half + style.kerb_m
    side_out = kerb_out + style.side_m
    region = (r >= style.paved_half).astype(np.uint8)
    region += r >= kerb_out
    region += r >= side_out
    palette = np.array(
        [style.asphalt_rgb, (0.35, 0.35, 0.35), style.side_rgb, style.terrain_rgb], np.float32
    )
    weights = np.array(
        [[0.10, 0.12, 0.0], [0.08, 0.0, 0.0], [0.12, 0.2, 0.0], [0.15, 0.3, 0.25]], np.float32
    )
    w = weights[region]
    mod = 1.0 + w[..., 0] * grain + w[..., 1] * patches + w[..., 2] * big
    albedo = palette[region] * mod[..., None]
    on_road = np.nonzero((region == 0).ravel())[0]
    if on_road.size:
        ur, ar, fr = u.ravel()[on_road], a.ravel()[on_road], footprint.ravel()[on_road]
        lane_pos = np.mod(ur + np.float32(half), np.float32(style.lane_m)) - np.float32(
            style.lane_m / 2
        )
        tracks = np.exp(-(((np.abs(lane_pos) - 0.85) / 0.3) ** 2)) * fade_mid.ravel()[on_road]
        flat = albedo.reshape(-1, 3)
        sub = flat[on_road] * (1.0 - 0.15 * tracks)[:, None]
        marks = _markings(ur, ar, fr, style, noise.patches, a_mod.ravel()[on_road])
        centre = (np.abs(ur) < 0.5) & (style.lanes % 2 == 0)
        mark_rgb = np.where(
            centre[:, None],
            np.asarray(style.centre_rgb, np.float32),
            np.asarray(style.marking_rgb, np.float32),
        )
        flat[on_road] = sub + marks[:, None] * (mark_rgb - sub)
    shadow = _wall_shadows(scene, u, a, t, sun)
    if shadow is None:
        np.multiply(albedo, light, out=rgb)
    else:
        ambient = np.asarray(scene.lighting.ambient_rgb, np.float32)
        direct = light - ambient
        np.multiply(albedo, ambient + (1.0 - shadow)[..., None] * direct, out=rgb)


def _wall_shadows(scene: Scene, u: F32, a: F32, t: F32, sun: F64) -> F32 | None:
    """Fraction (0..1) of direct sun blocked by the roadside walls at each ground point."""
    walls = [w for w in scene.walls if w.kind in ("facade", "foliage")]
    if not walls or sun[2] < 0.03 or not scene.lighting.sun_visible:
        return None
    shadow = np.zeros(u.shape, dtype=np.float32)
    near = t < 400.0
    sx, sy, sz = (np.float32(v) for v in sun)
    for wall in walls:
        if abs(float(sy)) < 1e-3 or (wall.u - 0.0) * float(sy) < 0:
            continue  # the sun shines away from this wall: it casts onto the far side
        tau = (np.float32(wall.u) - u) / sy  # metres along the sun ray to the wall's plane
        n = len(wall.heights)
        block = np.floor((a + tau * sx) / np.float32(wall.block_m)).astype(np.int64) % n
        blocked = near & (tau > 0) & (tau * sz < wall.heights[block])
        shadow = np.maximum(shadow, blocked.astype(np.float32) * np.float32(0.85))
    return shadow


def _markings(u: F32, a: F32, fp: F32, style: RoadStyle, patches: F32, a_mod: F32) -> F32:
    """Coverage (0..1) of lane markings, box-filtered over the pixel footprint."""
    fp_u = np.maximum(fp, 1e-3)
    half = style.half_width

    def line(u0: float, hw: float) -> F32:
        lo = np.maximum(u0 - hw, u - fp_u / 2)
        hi = np.minimum(u0 + hw, u + fp_u / 2)
        return np.asarray(np.clip((hi - lo) / fp_u, 0.0, 1.0), dtype=np.float32)

    dash, period = style.dash_m
    phase = np.mod(a, np.float32(period))
    fp_a = np.minimum(fp_u * 8.0, period)
    lo = np.maximum(0.0, phase - fp_a / 2)
    hi = np.minimum(dash, phase + fp_a / 2)
    dashed = np.clip((hi - lo) / fp_a, 0.0, 1.0) + np.clip(
        (phase + fp_a / 2 - period) / fp_a, 0.0, 1.0
    )
    cover = line(-half + 0.3, 0.08) + line(half - 0.3, 0.08)
    for k in range(1, style.lanes):
        cover = cover + line(-half + k * style.lane_m, 0.07) * dashed
    wear = 1.0 - style.marking_wear * np.clip(
        0.5 + 0.5 * lookup(patches, a_mod * 3.0, u * 3.0), 0, 1
    )
    return np.asarray(np.clip(cover, 0.0, 1.0) * wear, dtype=np.float32)
