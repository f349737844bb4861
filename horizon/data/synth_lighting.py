"""Light for a synthetic sequence: sun, sky and haze presets, and the light a surface receives.

A preset is drawn once per sequence (:func:`sample_lighting`); colours are linear RGB. The renderer
(:mod:`horizon.data.synth_render`) turns the global sun direction into each frame's local frame and
asks :meth:`Lighting.irradiance` how much light a surface of a given normal receives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from horizon.data.synth_options import SceneOptions

# float32 arrays by convention (numpy's type stubs lose the dtype through arithmetic).
F32 = npt.NDArray[Any]
F64 = npt.NDArray[np.float64]
LIGHTING_NAMES = ("day", "overcast", "dusk", "fog", "glare")
LIGHTING_WEIGHTS = (0.45, 0.2, 0.12, 0.08, 0.15)


@dataclass(frozen=True)
class Lighting:
    """Sun, sky and haze (linear RGB)."""

    name: str
    sun_dir: tuple[float, float, float]  # global frame: x east, y north, z up (unit)
    sun_rgb: tuple[float, float, float]
    ambient_rgb: tuple[float, float, float]
    sky_zenith: tuple[float, float, float]
    sky_horizon: tuple[float, float, float]
    fog_rgb: tuple[float, float, float]
    fog_distance_m: float
    cloud_cover: float  # 0 clear .. 1 overcast
    sun_visible: bool
    exposure: float

    def irradiance(self, normal: F64, sun: F64) -> F32:
        """Ambient plus Lambertian sun light on a surface with unit ``normal`` (float32 RGB).

        ``normal`` and ``sun`` (the unit direction towards the sun) are in the same frame.
        """
        lambert = max(0.0, float(normal @ sun))
        return (np.asarray(self.ambient_rgb) + np.asarray(self.sun_rgb) * lambert).astype(
            np.float32
        )


def sample_lighting(
    rng: np.random.Generator, options: SceneOptions, forward_azimuth: float = 0.0
) -> Lighting:
    """A light preset; ``glare`` puts a low sun near ``forward_azimuth`` (the road's heading)."""
    name = str(rng.choice(LIGHTING_NAMES, p=LIGHTING_WEIGHTS)) if options.weather else "day"
    az = rng.uniform(0, 2 * math.pi)
    if name == "glare":
        az = forward_azimuth + rng.normal(0.0, 0.35)
    elev = {
        "day": rng.uniform(25, 65),
        "overcast": rng.uniform(20, 60),
        "dusk": rng.uniform(1, 8),
        "fog": rng.uniform(15, 50),
        "glare": rng.uniform(4, 15),
    }[name]
    e = math.radians(elev)
    sun_dir = (math.cos(e) * math.cos(az), math.cos(e) * math.sin(az), math.sin(e))
    jitter = rng.uniform(0.9, 1.1, size=3)

    def col(r: float, g: float, b: float, k: float = 1.0) -> tuple[float, float, float]:
        return (float(r * k * jitter[0]), float(g * k * jitter[1]), float(b * k * jitter[2]))

    if name == "day" or name == "glare":
        return Lighting(
            name,
            sun_dir,
            col(1.0, 0.95, 0.85, 2.4),
            col(0.35, 0.4, 0.5),
            col(0.18, 0.32, 0.75),
            col(0.65, 0.75, 0.9),
            col(0.7, 0.78, 0.9),
            float(rng.uniform(800, 4000)) if options.weather else 1e9,
            float(rng.uniform(0.0, 0.6)) if options.sky_detail else 0.0,
            options.sky_detail,
            float(rng.uniform(0.8, 1.2)),
        )
    if name == "overcast":
        return Lighting(
            name,
            sun_dir,
            col(0.6, 0.6, 0.62, 0.5),
            col(0.6, 0.62, 0.66),
            col(0.55, 0.58, 0.62),
            col(0.75, 0.77, 0.8),
            col(0.72, 0.74, 0.77),
            float(rng.uniform(400, 2000)),
            float(rng.uniform(0.8, 1.0)),
            False,
            float(rng.uniform(0.9, 1.3)),
        )
    if name == "dusk":
        return Lighting(
            name,
            sun_dir,
            col(1.0, 0.55, 0.25, 1.2),
            col(0.16, 0.14, 0.2),
            col(0.08, 0.1, 0.3),
            col(0.9, 0.5, 0.3),
            col(0.55, 0.4, 0.35),
            float(rng.uniform(600, 3000)),
            float(rng.uniform(0.0, 0.7)),
            True,
            float(rng.uniform(1.5, 2.5)),
        )
    # fog
    return Lighting(
        name,
        sun_dir,
        col(0.5, 0.5, 0.5, 0.4),
        col(0.55, 0.56, 0.58),
        col(0.65, 0.66, 0.68),
        col(0.72, 0.73, 0.74),
        col(0.72, 0.73, 0.74),
        float(rng.uniform(60, 250)),
        1.0,
        False,
        float(rng.uniform(0.9, 1.2)),
    )
