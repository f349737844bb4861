"""The road's cross-section and paint in a synthetic sequence: lanes, markings, kerbs and verges.

Lateral offsets ``u`` are metres from the centreline, left positive; :mod:`horizon.data.synth_ground`
shades the ground by them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RoadStyle:
    lanes: int
    lane_m: float
    ego_lane: int  # 0 = rightmost
    asphalt_rgb: tuple[float, float, float]
    marking_rgb: tuple[float, float, float]
    centre_rgb: tuple[float, float, float]
    kerb_m: float
    parking_m: float  # paved parking strip beyond the outer lanes (0: none)
    side_m: float  # sidewalk or verge width beyond the kerb
    side_rgb: tuple[float, float, float]
    terrain_rgb: tuple[float, float, float]
    dash_m: tuple[float, float]  # dash length, period
    marking_wear: float

    @property
    def half_width(self) -> float:
        """Half the width of the driving lanes (m)."""
        return self.lanes * self.lane_m / 2.0

    @property
    def paved_half(self) -> float:
        """Half the width of the asphalt, parking strips included (m)."""
        return self.half_width + self.parking_m

    def lane_centre(self, lane: int) -> float:
        return -self.half_width + (lane + 0.5) * self.lane_m


def sample_road(rng: np.random.Generator, environment: str) -> RoadStyle:
    lanes = {"urban": [2, 2, 3, 4], "suburban": [2, 2, 3], "rural": [2], "motorway": [3, 4, 5, 6]}[
        environment
    ]
    n = int(rng.choice(lanes))
    grey = rng.uniform(0.06, 0.16)
    yellow = environment != "motorway" and rng.random() < 0.3
    white = (0.75, 0.75, 0.72)
    side = {"urban": 3.5, "suburban": 2.5, "rural": 1.5, "motorway": 3.0}[environment]
    return RoadStyle(
        lanes=n,
        lane_m=float(rng.uniform(2.9, 3.8)),
        ego_lane=int(rng.integers(0, max(1, n // 2))),
        asphalt_rgb=(grey, grey * rng.uniform(0.97, 1.03), grey * rng.uniform(0.97, 1.08)),
        marking_rgb=white,
        centre_rgb=(0.7, 0.55, 0.1) if yellow else white,
        kerb_m=float(rng.uniform(0.15, 0.4)) if environment in ("urban", "suburban") else 0.0,
        parking_m=float(rng.uniform(2.0, 2.6))
        if environment in ("urban", "suburban") and rng.random() < 0.6
        else 0.0,
        side_m=float(side * rng.uniform(0.6, 1.6)),
        side_rgb=(0.3, 0.3, 0.3) if environment == "urban" else (0.12, 0.16, 0.06),
        terrain_rgb=tuple(float(v) for v in rng.uniform([0.05, 0.08, 0.02], [0.2, 0.22, 0.08])),  # type: ignore[arg-type]
        dash_m=(float(rng.uniform(2.5, 6.0)), float(rng.uniform(9.0, 15.0))),
        marking_wear=float(rng.uniform(0.0, 0.7)),
    )
