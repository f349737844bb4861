"""What stands along a synthetic road: walls (facades, tree lines, guard rails), objects and the bonnet.

Positions are arc lengths ``s`` (metres) and lateral offsets ``u`` (metres, left positive) from the
centreline, so the scene stays put while the camera drives through it. Everything is sampled once
per sequence from its random generator; :mod:`horizon.data.synth_solids` draws it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from horizon.data.synth_road import RoadStyle

# float32 arrays by convention (numpy's type stubs lose the dtype through arithmetic).
F32 = npt.NDArray[Any]
# Linear albedos of common facade materials: render, brick, concrete, sandstone, white, dark cladding.
FACADE_PALETTE = (
    (0.45, 0.38, 0.3),
    (0.3, 0.13, 0.08),
    (0.36, 0.36, 0.35),
    (0.5, 0.42, 0.3),
    (0.62, 0.62, 0.6),
    (0.12, 0.12, 0.13),
    (0.42, 0.33, 0.28),
    (0.25, 0.27, 0.3),
)


@dataclass(frozen=True)
class Wall:
    """A vertical surface along the road at lateral offset ``u`` (facades, tree lines, guard rails).

    It is made of blocks of length ``block_m``; block ``k`` (``floor(s / block_m)``, cyclic over the
    arrays) has a height (0 means a gap) and a colour.
    """

    kind: str  # facade | foliage | rail
    u: float
    block_m: float
    heights: F32
    rgb: F32  # (n, 3) linear albedo per block
    texture: F32  # (n,) index into the sequence's photo patches, -1 for procedural
    window_m: tuple[float, float]  # window grid (along, up)


@dataclass(frozen=True)
class Box:
    """An upright box (sides aligned with the road at its position): a car body, pole or sign."""

    s: float
    u: float
    z0: float  # bottom above the road surface
    half: tuple[float, float, float]  # along, across, up (m)
    rgb: tuple[float, float, float]
    kind: str  # car | cabin | pole | sign | trunk
    speed: float = 0.0  # m/s along the road; with ``follow``: amplitude (m) of the gap's breathing
    follow: bool = False  # ``s`` is a gap ahead of the camera instead of a place on the road


@dataclass(frozen=True)
class Sphere:
    """A tree crown."""

    s: float
    u: float
    z: float
    radius: float
    rgb: tuple[float, float, float]


@dataclass(frozen=True)
class Hood:
    """The vehicle's bonnet seen at the bottom of a dashcam frame (fixed in the image).

    Its top edge is ``y = H (1 - height_frac) + bulge_frac H ((x - W/2) / (W/2))^2``.
    """

    height_frac: float
    bulge_frac: float
    rgb: tuple[float, float, float]


def sample_walls(
    rng: np.random.Generator, environment: str, road: RoadStyle, n_photos: int
) -> list[Wall]:
    """Walls on each side of the road for ``environment``; facades use ``n_photos`` photo textures."""
    walls = []
    edge = road.paved_half + road.kerb_m + road.side_m
    for side in (-1.0, 1.0):
        n = 64
        if environment == "urban" or (environment == "suburban" and rng.random() < 0.5):
            tall = environment == "urban"
            heights = rng.uniform(6, 28 if tall else 9, size=n) * (
                rng.random(n) > (0.1 if tall else 0.4)
            )
            palette = np.asarray(FACADE_PALETTE)[rng.integers(0, len(FACADE_PALETTE), size=n)]
            base = (
                palette * rng.uniform(0.92, 1.08, size=(n, 3)) * rng.uniform(0.7, 1.2, size=(n, 1))
            )
            tex = (
                np.where(rng.random(n) < 0.6, rng.integers(0, max(n_photos, 1), size=n), -1)
                if n_photos
                else np.full(n, -1)
            )
            walls.append(
                Wall(
                    "facade",
                    side * (edge + rng.uniform(0.0, 4.0 if tall else 8.0)),
                    float(rng.uniform(12, 30)),
                    heights.astype(np.float32),
                    base.astype(np.float32),
                    tex.astype(np.float32),
                    (float(rng.uniform(2.5, 4.0)), float(rng.uniform(2.8, 3.4))),
                )
            )
        elif environment in ("rural", "suburban") and rng.random() < 0.7:
            heights = rng.uniform(4, 16, size=n) * (rng.random(n) > 0.25)
            base = rng.uniform([0.03, 0.06, 0.02], [0.1, 0.16, 0.06], size=(n, 3))
            walls.append(
                Wall(
                    "foliage",
                    side * (edge + rng.uniform(2.0, 25.0)),
                    float(rng.uniform(8, 25)),
                    heights.astype(np.float32),
                    base.astype(np.float32),
                    np.full(n, -1, np.float32),
                    (1.0, 1.0),
                )
            )
        if environment == "motorway" and rng.random() < 0.8:
            heights = np.full(n, rng.uniform(0.6, 0.9), dtype=np.float32)
            base = np.tile(rng.uniform(0.3, 0.5, size=(1, 3)), (n, 1)).astype(np.float32)
            walls.append(
                Wall(
                    "rail",
                    side * (road.paved_half + rng.uniform(0.8, 2.0)),
                    50.0,
                    heights,
                    base,
                    np.full(n, -1, np.float32),
                    (1.0, 1.0),
                )
            )
    return walls


def sample_objects(
    rng: np.random.Generator,
    environment: str,
    road: RoadStyle,
    s_range: tuple[float, float],
    duration_s: float,
) -> tuple[list[Box], list[Sphere]]:
    """Poles, signs, trees, parked and moving cars along the stretch ``s_range`` (metres)."""
    boxes: list[Box] = []
    spheres: list[Sphere] = []
    s0, s1 = s_range
    edge = road.paved_half + road.kerb_m
    paint = [
        (0.6, 0.6, 0.62),
        (0.05, 0.05, 0.06),
        (0.5, 0.05, 0.04),
        (0.1, 0.15, 0.4),
        (0.35, 0.35, 0.36),
        (0.7, 0.7, 0.7),
    ]
    # Poles (street lights, signs) at regular spacing.
    if rng.random() < 0.8:
        spacing = rng.uniform(25, 60)
        side = rng.choice([-1.0, 1.0])
        for s in np.arange(s0 + rng.uniform(0, spacing), s1, spacing):
            u = side * (edge + rng.uniform(0.3, 1.5))
            h = rng.uniform(5, 9)
            boxes.append(
                Box(float(s), float(u), 0.0, (0.08, 0.08, h / 2), (0.3, 0.3, 0.32), "pole")
            )
            if rng.random() < 0.3:
                c = [(0.05, 0.15, 0.5), (0.6, 0.05, 0.05), (0.7, 0.7, 0.7), (0.05, 0.35, 0.1)][
                    int(rng.integers(4))
                ]
                boxes.append(
                    Box(
                        float(s),
                        float(u),
                        2.2,
                        (0.03, rng.uniform(0.3, 0.6), rng.uniform(0.3, 0.5)),
                        c,
                        "sign",
                    )
                )
    # Trees.
    if environment != "urban" or rng.random() < 0.4:
        spacing = rng.uniform(10, 40)
        for s in np.arange(s0 + rng.uniform(0, spacing), s1, spacing):
            side = rng.choice([-1.0, 1.0])
            u = side * (edge + rng.uniform(1.0, road.side_m + 6.0))
            trunk = rng.uniform(1.5, 3.5)
            r = rng.uniform(1.2, 3.5)
            g = rng.uniform(0.6, 1.2)
            boxes.append(
                Box(
                    float(s),
                    float(u),
                    0.0,
                    (0.15, 0.15, trunk / 2 + r / 2),
                    (0.12, 0.08, 0.05),
                    "trunk",
                )
            )
            spheres.append(
                Sphere(
                    float(s), float(u), trunk + r * 0.8, float(r), (0.05 * g, 0.12 * g, 0.03 * g)
                )
            )
    # Parked cars in the parking strips.
    if road.parking_m > 0:
        s = s0 + rng.uniform(0, 15)
        while s < s1:
            if rng.random() < 0.6:
                side = rng.choice([-1.0, 1.0])
                u = side * (road.half_width + road.parking_m / 2 + 0.1)
                _car(boxes, rng, float(s), float(u), paint, 0.0)
            s += rng.uniform(5.0, 20.0)
    # A lead car in the ego lane keeps a (breathing) gap; it never reaches the camera.
    if rng.random() < 0.5:
        gap = rng.uniform(9.0, 45.0)
        _car(
            boxes,
            rng,
            float(gap),
            road.lane_centre(road.ego_lane),
            paint,
            float(0.15 * gap),
            follow=True,
        )
    # Other cars move along the other lanes (some oncoming).
    n_cars = int(rng.integers(0, 6))
    for _ in range(n_cars):
        lanes = [k for k in range(road.lanes) if k != road.ego_lane]
        if not lanes:
            break
        lane = int(rng.choice(lanes))
        u = road.lane_centre(lane)
        oncoming = road.lanes <= 3 and lane >= road.lanes // 2 and environment != "motorway"
        v = rng.uniform(5, 30) * (-1.0 if oncoming else 1.0)
        s = rng.uniform(s0 + 8, s0 + 150)
        _car(boxes, rng, float(s), float(u), paint, float(v))
    return boxes, spheres


def _car(
    boxes: list[Box],
    rng: np.random.Generator,
    s: float,
    u: float,
    paint: list[tuple[float, float, float]],
    v: float,
    follow: bool = False,
) -> None:
    rgb = paint[int(rng.integers(len(paint)))]
    length, width, height = rng.uniform(3.8, 5.0), rng.uniform(1.7, 2.0), rng.uniform(0.7, 0.9)
    if rng.random() < 0.15:  # van or truck
        length, height = rng.uniform(5.5, 9.0), rng.uniform(2.0, 3.0)
    boxes.append(Box(s, u, 0.25, (length / 2, width / 2, height / 2), rgb, "car", v, follow))
    if height < 1.5:
        boxes.append(
            Box(
                s - 0.1 * length,
                u,
                0.25 + height,
                (length * 0.3, width * 0.45, 0.3),
                (0.03, 0.03, 0.04),
                "cabin",
                v,
                follow,
            )
        )
