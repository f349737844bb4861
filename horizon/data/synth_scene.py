"""What a synthetic sequence contains, as one value: the road, its surroundings and the light.

:func:`sample_scene` draws everything once per sequence from its random generator, in a fixed order
(light, far field, walls, objects, noise, bonnet) so that a seed always gives the same scene. The
parts live with their concepts: :mod:`horizon.data.synth_road` (lanes and paint),
:mod:`horizon.data.synth_roadside` (walls, objects, bonnet), :mod:`horizon.data.synth_far_field`
(silhouettes at infinity) and :mod:`horizon.data.synth_lighting` (sun, sky, haze);
:mod:`horizon.data.synth_render` draws the scene.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from horizon.data.synth_far_field import AZIMUTH_BINS, SilhouetteLayer, sample_silhouettes
from horizon.data.synth_lighting import LIGHTING_NAMES, LIGHTING_WEIGHTS, Lighting, sample_lighting
from horizon.data.synth_options import ENVIRONMENTS, SceneOptions
from horizon.data.synth_road import RoadStyle, sample_road
from horizon.data.synth_roadside import Box, Hood, Sphere, Wall, sample_objects, sample_walls
from horizon.data.synth_texture import NoiseSet

__all__ = [
    "AZIMUTH_BINS",
    "ENVIRONMENTS",
    "LIGHTING_NAMES",
    "LIGHTING_WEIGHTS",
    "Box",
    "Hood",
    "Lighting",
    "RoadStyle",
    "Scene",
    "SceneOptions",
    "SilhouetteLayer",
    "Sphere",
    "Wall",
    "sample_environment",
    "sample_lighting",
    "sample_road",
    "sample_scene",
    "sample_silhouettes",
]

# float32 arrays by convention (numpy's type stubs lose the dtype through arithmetic).
F32 = npt.NDArray[Any]


@dataclass(frozen=True)
class Scene:
    environment: str
    options: SceneOptions
    road: RoadStyle
    lighting: Lighting
    silhouettes: tuple[SilhouetteLayer, ...]
    walls: tuple[Wall, ...]
    boxes: tuple[Box, ...]
    spheres: tuple[Sphere, ...]
    noise: NoiseSet
    photos: tuple[F32, ...] = field(default=())
    photo_detail: tuple[F32, ...] = field(default=())
    hood: Hood | None = None

    def without_silhouettes(self) -> Scene:
        return replace(self, silhouettes=())


def sample_environment(rng: np.random.Generator, options: SceneOptions) -> str:
    """The scene's kind: ``options.environment`` or a random one of ``ENVIRONMENTS``."""
    env = options.environment or str(rng.choice(ENVIRONMENTS, p=[0.35, 0.25, 0.2, 0.2]))
    if env not in ENVIRONMENTS:
        raise ValueError(f"environment {env!r} is not one of {ENVIRONMENTS}")
    return env


def sample_scene(
    rng: np.random.Generator,
    options: SceneOptions,
    environment: str,
    road: RoadStyle,
    s_range: tuple[float, float],
    duration_s: float,
    photos: tuple[F32, ...] = (),
    photo_detail: tuple[F32, ...] = (),
    forward_azimuth: float = 0.0,
    hood_probability: float = 0.0,
) -> Scene:
    """Sample the scene along the stretch of road ``s_range`` (metres) driven in ``duration_s``.

    ``forward_azimuth`` is the road's heading at the start (a glaring sun is put ahead);
    ``hood_probability`` the chance that the vehicle's bonnet shows at the bottom of the frame.
    """
    env = environment
    lighting = sample_lighting(rng, options, forward_azimuth)
    silhouettes = sample_silhouettes(rng, env) if options.silhouettes else ()
    walls = sample_walls(rng, env, road, len(photos)) if options.walls else []
    boxes, spheres = (
        sample_objects(rng, env, road, s_range, duration_s) if options.objects else ([], [])
    )
    noise = NoiseSet.sample(rng)
    hood = None
    if options.objects and rng.random() < hood_probability:
        grey = rng.uniform(0.02, 0.3)
        hood = Hood(
            float(rng.uniform(0.05, 0.16)),
            float(rng.uniform(0.0, 0.06)),
            (float(grey), float(grey * rng.uniform(0.9, 1.1)), float(grey * rng.uniform(0.9, 1.2))),
        )
    return Scene(
        env,
        options,
        road,
        lighting,
        silhouettes,
        tuple(walls),
        tuple(boxes),
        tuple(spheres),
        noise,
        photos,
        photo_detail,
        hood=hood,
    )
