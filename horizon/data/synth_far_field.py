"""The far field of a synthetic sequence: outlines at infinity above (or below) the true horizon.

Hills, tree lines and city skylines are elevation profiles over the global azimuth, sampled once per
sequence; being at infinity they show no parallax, and the visible horizon they make is rarely the
geometric one. :mod:`horizon.data.synth_sky` draws them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from horizon.data.synth_texture import noise_1d

# float32 arrays by convention (numpy's type stubs lose the dtype through arithmetic).
F32 = npt.NDArray[Any]
AZIMUTH_BINS = 4096


@dataclass(frozen=True)
class SilhouetteLayer:
    """A far-away outline (at infinity for parallax): elevation in radians over global azimuth bins."""

    kind: str  # hills | trees | skyline
    elevation: F32  # (AZIMUTH_BINS,) radians above the geometric horizon (may dip below it)
    rgb: tuple[float, float, float]
    distance_m: float  # for haze only

    def elevation_at(self, azimuth: float) -> float:
        index = int((azimuth % (2 * math.pi)) / (2 * math.pi) * AZIMUTH_BINS) % AZIMUTH_BINS
        return float(self.elevation[index])


def _skyline(rng: np.random.Generator, base: float, top: float) -> F32:
    out = np.full(AZIMUTH_BINS, base, dtype=np.float32)
    i = 0
    while i < AZIMUTH_BINS:
        width = int(rng.integers(6, 60))
        if rng.random() < 0.8:
            out[i : i + width] = base + rng.uniform(0.1, 1.0) ** 2 * (top - base)
        i += width + int(rng.integers(0, 12))
    return out


def sample_silhouettes(rng: np.random.Generator, environment: str) -> tuple[SilhouetteLayer, ...]:
    layers = []
    deg = math.radians
    if rng.random() < 0.85:
        base = deg(rng.uniform(-0.2, 1.5))
        amp = deg(rng.uniform(0.2, 3.0))
        prof = base + amp * np.clip(noise_1d(rng, AZIMUTH_BINS, 3.0) * 0.5 + 0.6, 0.0, None)
        shade = rng.uniform(0.25, 0.5)
        layers.append(
            SilhouetteLayer(
                "hills",
                prof.astype(np.float32),
                (shade * 0.8, shade * 0.9, shade * 1.1),
                float(rng.uniform(3e3, 2e4)),
            )
        )
    if environment in ("urban", "suburban") and rng.random() < 0.6:
        prof = _skyline(rng, deg(rng.uniform(0.0, 0.8)), deg(rng.uniform(1.5, 7.0)))
        g = rng.uniform(0.2, 0.45)
        layers.append(
            SilhouetteLayer("skyline", prof, (g, g, g * 1.08), float(rng.uniform(1e3, 5e3)))
        )
    if environment in ("rural", "suburban", "motorway") and rng.random() < 0.7:
        base = deg(rng.uniform(0.0, 1.0))
        prof = base + deg(rng.uniform(0.2, 1.2)) * np.abs(noise_1d(rng, AZIMUTH_BINS, 1.3)) * 0.7
        mask = np.repeat(rng.random(AZIMUTH_BINS // 64) < 0.7, 64)
        prof = np.where(mask, prof, deg(-0.5)).astype(np.float32)
        g = rng.uniform(0.08, 0.2)
        layers.append(
            SilhouetteLayer(
                "trees", prof, (g * 0.8, g * 1.1, g * 0.7), float(rng.uniform(600, 2500))
            )
        )
    return tuple(layers)
