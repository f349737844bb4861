"""What stands on the ground of a synthetic frame: roadside walls, boxes and tree crowns.

Walls along the road are quadratic surfaces ``l = kappa d^2 / 2 + u`` (local frame of
:mod:`horizon.data.synth_camera`) cut into blocks of varying height (facades with windows or photo
textures, tree lines, guard rails); objects are boxes (cars with contact shadows, poles, signs,
trunks) and spheres (tree crowns, which also shade the ground), each ray-tested only inside its
projected bounding rectangle. Each stage draws a surface only where it is nearer than what the
:class:`~horizon.data.synth_rays.Canvas` already holds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from horizon.data.synth_ground import ground_z
from horizon.data.synth_rays import GROUND, OBJECT, WALL, Canvas, FrameView, PixelCamera
from horizon.data.synth_roadside import Box, Sphere, Wall
from horizon.data.synth_scene import Scene
from horizon.data.synth_texture import TEXTURE_SIZE, lookup

# float32 arrays by convention (numpy's type stubs lose the dtype through arithmetic).
F32 = npt.NDArray[Any]

OBJECT_RANGE_M = (-8.0, 260.0)  # objects are drawn only this far behind / ahead of the camera


def shade_wall(scene: Scene, wall: Wall, canvas: Canvas, view: FrameView) -> None:
    """Draw ``wall`` where its surface is nearer than what ``canvas`` holds."""
    rgb, depth, classes = canvas.rgb, canvas.depth, canvas.classes
    road, cam, df, dl, dz, sun = view.road, view.cam, view.df, view.dl, view.dz, view.sun
    light = scene.lighting
    # l(t) - kappa/2 d(t)^2 = u: a2 t^2 + b1 t + c0 = 0.
    a2 = np.float32(-0.5 * road.kappa) * df * df
    c0 = np.float32(cam[1] - wall.u)
    t = smallest_positive_root(a2, dl, c0)
    candidate = t < depth
    if not candidate.any():
        return
    idx = np.nonzero(candidate.ravel())[0]
    tt = t.ravel()[idx]
    d = tt * df.ravel()[idx]
    lat = np.float32(cam[1]) + tt * dl.ravel()[idx]
    z = np.float32(cam[2]) + tt * dz.ravel()[idx]
    zrel = z - ground_z(road, d, lat)
    a = np.float32(road.s) + d
    n = len(wall.heights)
    block = np.floor(a / np.float32(wall.block_m)).astype(np.int64) % n
    height = wall.heights[block]
    noise = scene.noise
    a_mod = np.mod(a, np.float32(4096.0))
    if wall.kind == "foliage":
        height = height + 1.5 * lookup(noise.patches, a_mod * 0.7, np.zeros_like(a_mod) + 7.0)
    ok = (d > -3.0) & (zrel >= 0.0) & (zrel <= height) & (wall.heights[block] > 0)
    if wall.kind == "rail":
        posts = np.mod(a, np.float32(4.0)) < 0.15
        ok &= (zrel > 0.45 * height) | posts
    idx, zrel, a, block, a_mod, height, tt = (
        idx[ok],
        zrel[ok],
        a[ok],
        block[ok],
        a_mod[ok],
        height[ok],
        tt[ok],
    )
    if idx.size == 0:
        return
    normal = np.array([0.0, -math.copysign(1.0, wall.u), 0.0])
    base = wall.rgb[block]
    if wall.kind == "facade":
        wx, wz = wall.window_m
        fa = np.mod(a, np.float32(wx)) / wx
        fz = np.mod(zrel, np.float32(wz)) / wz
        window = (
            (fa > 0.2)
            & (fa < 0.8)
            & (fz > 0.3)
            & (fz < 0.85)
            & (zrel > 3.0)
            & (zrel < height - 1.0)
        )
        albedo = base * (1.0 + 0.15 * lookup(noise.patches, a_mod * 2.0, zrel * 2.0))[:, None]
        if scene.photos:
            tex = wall.texture[block].astype(np.int64)
            use = tex >= 0
            if use.any():
                scale = np.float32(TEXTURE_SIZE / wall.block_m)
                photo = np.empty_like(albedo)
                for k in np.unique(tex[use]):
                    sel = tex == k
                    photo[sel] = lookup(
                        scene.photos[int(k)], a_mod[sel] * scale, -zrel[sel] * scale
                    )
                albedo = np.where(use[:, None], photo, albedo)
                window &= ~use
        glass = np.asarray(scene.lighting.sky_horizon, np.float32) * 0.12
        albedo = np.where(window[:, None], glass, albedo)
        shade = light.irradiance(normal, sun)
        color = albedo * shade
    elif wall.kind == "foliage":
        leaf = lookup(noise.foliage, a_mod * 8.0, zrel * 8.0)
        albedo = base * np.clip(1.0 + 0.45 * leaf, 0.2, None)[:, None]
        shade = 0.5 * (
            light.irradiance(normal, sun) + light.irradiance(np.array([0.0, 0.0, 1.0]), sun)
        )
        color = (
            albedo * shade * np.clip(0.55 + 0.45 * zrel / np.maximum(height, 1.0), 0, 1)[:, None]
        )
    else:
        color = base * light.irradiance(np.array([0.0, 0.0, 1.0]), sun) * 0.8
    rgb.reshape(-1, 3)[idx] = color
    depth.ravel()[idx] = tt
    classes.ravel()[idx] = WALL


def draw_objects(
    scene: Scene,
    camera: PixelCamera,
    time: float,
    canvas: Canvas,
    view: FrameView,
    g_d: F32,
    g_l: F32,
) -> None:
    """Tree-crown shadows, then boxes (cars, poles, signs, trunks) and crowns at ``time`` (s).

    ``g_d``, ``g_l``: where each pixel's ray meets the ground (:func:`synth_ground.ground_hits`).
    """
    road, sun = view.road, view.sun
    light = scene.lighting
    if light.sun_visible and sun[2] > 0.05:
        for sphere in scene.spheres:
            d = sphere.s - road.s
            if OBJECT_RANGE_M[0] < d < 120.0:
                _crown_shadow(scene, camera, sphere, d, canvas, view, g_d, g_l)
    for box in scene.boxes:
        if box.follow:
            d = box.s + box.speed * math.sin(0.3 * time + box.u)
        else:
            d = box.s + box.speed * time - road.s
        if not OBJECT_RANGE_M[0] < d < OBJECT_RANGE_M[1]:
            continue
        _box(scene, camera, box, d, canvas, view, g_d, g_l)
    for sphere in scene.spheres:
        d = sphere.s - road.s
        if OBJECT_RANGE_M[0] < d < OBJECT_RANGE_M[1]:
            _sphere(scene, camera, sphere, d, canvas, view)


def _box(
    scene: Scene,
    camera: PixelCamera,
    box: Box,
    d: float,
    canvas: Canvas,
    view: FrameView,
    g_d: F32,
    g_l: F32,
) -> None:
    """Ray-test ``box`` at distance ``d`` ahead inside its projected rectangle; cars get a shadow."""
    rgb, depth, classes = canvas.rgb, canvas.depth, canvas.classes
    road, cam, rot, sun = view.road, view.cam, view.rot, view.sun
    df, dl, dz = view.df, view.dl, view.dz
    light = scene.lighting
    lat = 0.5 * road.kappa * d * d + box.u
    alpha = math.atan(road.kappa * d)
    hx, hy, hz = box.half
    centre = np.array(
        [
            d,
            lat,
            float(ground_z(road, np.array(d, np.float32), np.array(lat, np.float32))) + box.z0 + hz,
        ]
    )
    ca, sa = math.cos(alpha), math.sin(alpha)
    axes = np.array([[ca, sa, 0.0], [-sa, ca, 0.0], [0.0, 0.0, 1.0]])  # rows: box axes in local
    signs = np.array(
        [[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64
    )
    corners = centre + (signs * np.array([hx, hy, hz])) @ axes
    if box.kind == "car":  # include the contact shadow's footprint
        corners = np.vstack(
            [corners, centre + (signs * np.array([hx + 0.4, hy + 0.4, hz])) @ axes - [0, 0, hz]]
        )
    rect = camera.bounding_rect(corners, cam, rot)
    if rect is None:
        return
    x0, x1, y0, y1 = rect
    sl = (slice(y0, y1), slice(x0, x1))
    rf, rl, rz = df[sl], dl[sl], dz[sl]
    o = axes @ (cam - centre)
    bx = np.float32(axes[0, 0]) * rf + np.float32(axes[0, 1]) * rl
    by = np.float32(axes[1, 0]) * rf + np.float32(axes[1, 1]) * rl
    bz = rz
    if box.kind == "car":
        # Contact shadow on the ground under the car.
        gx = np.float32(axes[0, 0]) * (g_d[sl] - np.float32(centre[0])) + np.float32(axes[0, 1]) * (
            g_l[sl] - np.float32(centre[1])
        )
        gy = np.float32(axes[1, 0]) * (g_d[sl] - np.float32(centre[0])) + np.float32(axes[1, 1]) * (
            g_l[sl] - np.float32(centre[1])
        )
        inside = np.clip(
            1.3 - np.maximum(np.abs(gx) / (hx + 0.3), np.abs(gy) / (hy + 0.2)), 0.0, 1.0
        )
        ground = classes[sl] == GROUND
        rgb[sl] *= np.where(ground, 1.0 - 0.75 * np.clip(inside * 3.0, 0, 1), 1.0)[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        tmin = np.full(rf.shape, -np.inf, dtype=np.float32)
        tmax = np.full(rf.shape, np.inf, dtype=np.float32)
        face = np.zeros(rf.shape, dtype=np.int8)
        for axis, (comp, half) in enumerate(zip((bx, by, bz), (hx, hy, hz), strict=True)):
            inv = 1.0 / np.where(np.abs(comp) < 1e-9, np.float32(1e-9), comp)
            ta = (-half - o[axis]) * inv
            tb = (half - o[axis]) * inv
            lo, hi = np.minimum(ta, tb), np.maximum(ta, tb)
            better = lo > tmin
            face = np.where(
                better, np.int8(axis + 1) * np.where(comp < 0, 1, -1).astype(np.int8), face
            )
            tmin = np.maximum(tmin, lo)
            tmax = np.minimum(tmax, hi)
    hit = (tmax >= tmin) & (tmin > 0) & (tmin < depth[sl])
    if not hit.any():
        return
    base = np.asarray(box.rgb, np.float32)
    out = rgb[sl]
    for code in np.unique(face[hit]):
        sel = hit & (face == code)
        axis = abs(int(code)) - 1
        normal = axes[axis] * math.copysign(1.0, float(code))
        color = np.broadcast_to(base * light.irradiance(normal, sun), (int(sel.sum()), 3)).copy()
        if box.kind == "car" and axis == 0 and code < 0:  # rear face: tail lights, bumper
            t_sel = tmin[sel]
            py = o[1] + t_sel * by[sel]
            pz = o[2] + t_sel * bz[sel]
            lights = (np.abs(py) > 0.65 * hy) & (pz > 0.2 * hz) & (pz < 0.7 * hz)
            color[lights] = (0.5, 0.02, 0.02)
            color[pz < -0.5 * hz] *= 0.35
        out[sel] = color
    depth[sl] = np.where(hit, tmin, depth[sl])
    classes[sl] = np.where(hit, OBJECT, classes[sl])


def _sphere(
    scene: Scene, camera: PixelCamera, sphere: Sphere, d: float, canvas: Canvas, view: FrameView
) -> None:
    """Ray-test a tree crown at distance ``d`` ahead inside its projected rectangle."""
    rgb, depth, classes = canvas.rgb, canvas.depth, canvas.classes
    road, cam, rot, sun = view.road, view.cam, view.rot, view.sun
    df, dl, dz = view.df, view.dl, view.dz
    lat = 0.5 * road.kappa * d * d + sphere.u
    centre = np.array(
        [
            d,
            lat,
            float(ground_z(road, np.array(d, np.float32), np.array(lat, np.float32))) + sphere.z,
        ]
    )
    r = sphere.radius
    corners = centre + r * np.array(
        [[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float
    )
    rect = camera.bounding_rect(corners, cam, rot)
    if rect is None:
        return
    x0, x1, y0, y1 = rect
    sl = (slice(y0, y1), slice(x0, x1))
    oc = (cam - centre).astype(np.float32)
    rf, rl, rz = df[sl], dl[sl], dz[sl]
    b = rf * oc[0] + rl * oc[1] + rz * oc[2]
    c = np.float32(oc @ oc - r * r)
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    hit = (disc > 0) & (t > 0) & (t < depth[sl])
    if not hit.any():
        return
    th = t[hit]
    nx = (oc[0] + th * rf[hit]) / r
    ny = (oc[1] + th * rl[hit]) / r
    nz = (oc[2] + th * rz[hit]) / r
    light = scene.lighting
    lambert = np.clip(nx * sun[0] + ny * sun[1] + nz * sun[2], 0.0, 1.0)
    leaf = lookup(scene.noise.foliage, (nx + ny * 0.7) * 60.0 + sphere.s, nz * 60.0)
    base = np.asarray(sphere.rgb, np.float32) * np.clip(1.0 + 0.5 * leaf, 0.2, None)[:, None]
    shade = (
        np.asarray(light.ambient_rgb, np.float32) * (0.6 + 0.4 * nz)[:, None]
        + np.asarray(light.sun_rgb, np.float32) * lambert[:, None]
    )
    out = rgb[sl]
    out[hit] = base * shade
    depth[sl] = np.where(hit, t, depth[sl])
    classes[sl] = np.where(hit, OBJECT, classes[sl])


def _crown_shadow(
    scene: Scene,
    camera: PixelCamera,
    sphere: Sphere,
    d: float,
    canvas: Canvas,
    view: FrameView,
    g_d: F32,
    g_l: F32,
) -> None:
    """Darken the ground where a tree crown blocks the sun (a soft-edged, leafy ellipse)."""
    rgb, classes = canvas.rgb, canvas.classes
    road, cam, rot, sun = view.road, view.cam, view.rot, view.sun
    lat = 0.5 * road.kappa * d * d + sphere.u
    ground_c = float(ground_z(road, np.array(d, np.float32), np.array(lat, np.float32)))
    centre = np.array([d, lat, ground_c + sphere.z])
    sz = max(float(sun[2]), 0.15)
    foot = centre[:2] - sphere.z / sz * sun[:2]
    reach = sphere.radius / sz
    corners = np.array(
        [[foot[0] + i * reach, foot[1] + j * reach, ground_c] for i in (-1, 1) for j in (-1, 1)]
    )
    rect = camera.bounding_rect(corners, cam, rot)
    if rect is None:
        return
    x0, x1, y0, y1 = rect
    sl = (slice(y0, y1), slice(x0, x1))
    ground = classes[sl] == GROUND
    if not ground.any():
        return
    pd, pl = g_d[sl], g_l[sl]
    pz = ground_z(road, pd, pl)
    vx = np.float32(centre[0]) - pd
    vy = np.float32(centre[1]) - pl
    vz = np.float32(centre[2]) - pz
    along = vx * np.float32(sun[0]) + vy * np.float32(sun[1]) + vz * np.float32(sun[2])
    perp2 = vx * vx + vy * vy + vz * vz - along * along
    r2 = np.float32(sphere.radius**2)
    leaves = lookup(scene.noise.foliage, pd * 6.0 + sphere.s, pl * 6.0)
    cover = np.clip((1.0 - perp2 / r2) * 4.0, 0.0, 1.0) * np.clip(0.75 + 0.3 * leaves, 0.0, 1.0)
    cover = np.where(ground & (along > 0), cover, 0.0)
    light = scene.lighting
    ambient = np.asarray(light.ambient_rgb, np.float32)
    full = light.irradiance(np.array([0.0, 0.0, 1.0]), sun)
    keep = ambient / full  # the ground's light with the sun blocked, relative to full light
    rgb[sl] *= 1.0 - cover[..., None] * (1.0 - keep)


def smallest_positive_root(a2: F32, b1: F32, c0: np.float32) -> F32:
    """Smallest positive root of ``a2 t^2 + b1 t + c0 = 0`` per element (inf where none)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = b1 * b1 - 4.0 * a2 * c0
        root = np.sqrt(np.maximum(disc, 0.0))
        q = -0.5 * (b1 + np.where(b1 >= 0, root, -root))
        r1 = np.where(np.abs(a2) > 1e-12, q / a2, np.inf)
        r2 = c0 / q
        r1 = np.where(r1 > 0, r1, np.inf)
        r2 = np.where(r2 > 0, r2, np.inf)
        t = np.where(disc >= 0, np.minimum(r1, r2), np.inf)
    return np.asarray(t, dtype=np.float32)
