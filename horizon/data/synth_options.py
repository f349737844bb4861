"""The switches of a synthetic scene: which parts
:func:`~horizon.data.synth_scene.sample_scene` draws, and the environments it draws from.

They live apart from the scene so that the parts' samplers (e.g. :mod:`horizon.data.synth_lighting`)
read them without importing the scene that imports them.
"""

from __future__ import annotations

from dataclasses import dataclass

ENVIRONMENTS = ("urban", "suburban", "rural", "motorway")


@dataclass(frozen=True)
class SceneOptions:
    """Switches for the scene's parts (all on by default); tests turn parts off to isolate geometry.

    Attributes:
        silhouettes: distant hills, tree lines and skylines above the true horizon.
        relief: road slope, banking and vertical curves (off: level road; curves in plan are kept).
        walls: facades, tree lines and guard rails along the road.
        objects: poles, signs, trees, parked cars and cars ahead.
        markings: lane markings, kerbs and verges (off: the whole ground is one material).
        sky_detail: sun and clouds.
        weather: fog, dusk and overcast presets (off: clear daylight without haze).
        post: motion blur, glare, noise, colour model, vignetting (off: plain tone mapping).
        environment: force one of ``ENVIRONMENTS`` (None: random).
    """

    silhouettes: bool = True
    relief: bool = True
    walls: bool = True
    objects: bool = True
    markings: bool = True
    sky_detail: bool = True
    weather: bool = True
    post: bool = True
    environment: str | None = None

    @classmethod
    def bare(cls) -> SceneOptions:
        """Level ground and sky only: the far ground edge is exactly the geometric horizon."""
        return cls(False, False, False, False, False, False, False, False, "rural")
