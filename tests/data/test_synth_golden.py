"""Fixed-seed synthetic renders against a golden file: a refactor of the renderer must not move a pixel.

``tests/golden/synth_render.npz`` holds, for each case of :data:`CASES`, the ray caster's raw output
(linear RGB as float16, the class map) for one frame at 96x54. On the machine that wrote it the
renders match exactly; the tolerances below only absorb float32 rounding differences of other
CPUs' SIMD paths. Regenerate it (only after a change to the renderer that is meant to change
pixels) with::

    .venv/bin/python -m tests.data.test_synth_golden
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from horizon.data import synth
from horizon.data.synth_render import Renderer, RenderResult
from horizon.data.synth_scene import SceneOptions

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "synth_render.npz"
SIZE = (96, 54)
FRAME = 3  # of 4: the vehicle has moved, cars have driven
# Values allowed to differ per case: rounding on another CPU may flip one float16 step or one
# grazing ray; a real change moves more (softening the silhouettes' edge shading moves 27 values).
MOVED_PIXELS = 3
# (environment, seed, with photo textures): between them every stage of the renderer runs:
# facades with windows and photos, tree lines, guard rails, boxes, crowns and their shadows,
# silhouettes, sun glare, overcast and fog, and the bonnet.
CASES = (
    ("urban", 0, True),
    ("urban", 1, False),
    ("suburban", 2, True),
    ("rural", 1, False),
    ("rural", 3, False),
    ("motorway", 3, False),
)


def write_photos(folder: Path) -> list[str]:
    """Three fixed random photos for the texture cases (the same bytes on every machine)."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for i in range(3):
        image = rng.integers(0, 255, size=(80, 120, 3), dtype=np.uint8)
        cv2.imwrite(str(folder / f"p{i}.png"), image)
    return synth.list_texture_images([folder])


def render_case(environment: str, seed: int, textures: list[str] | None) -> RenderResult:
    plan = synth.plan_sequence(
        0,
        FRAME + 1,
        seed=seed,
        size=SIZE,
        options=SceneOptions(environment=environment),
        textures=textures,
    )
    return Renderer(plan.track, plan.scene).render(FRAME)


def case_key(environment: str, seed: int, photos: bool) -> str:
    return f"{environment}_{seed}{'_photos' if photos else ''}"


def render_all(photo_dir: Path) -> dict[str, np.ndarray]:
    textures = write_photos(photo_dir)
    out: dict[str, np.ndarray] = {}
    for environment, seed, photos in CASES:
        result = render_case(environment, seed, textures if photos else None)
        key = case_key(environment, seed, photos)
        out[f"{key}/rgb"] = result.rgb.astype(np.float16)
        out[f"{key}/classes"] = result.classes
    return out


@pytest.fixture(scope="module")
def renders(tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    return render_all(tmp_path_factory.mktemp("photos"))


@pytest.fixture(scope="module")
def golden() -> dict[str, np.ndarray]:
    with np.load(GOLDEN) as data:
        return {key: data[key] for key in data.files}


def test_golden_has_every_case(golden: dict[str, np.ndarray]) -> None:
    keys = {case_key(*case) for case in CASES}
    assert {key.split("/")[0] for key in golden} == keys


@pytest.mark.parametrize("case", CASES, ids=lambda c: case_key(*c))
def test_render_matches_golden(
    case: tuple[str, int, bool], renders: dict[str, np.ndarray], golden: dict[str, np.ndarray]
) -> None:
    key = case_key(*case)
    classes, want_classes = renders[f"{key}/classes"], golden[f"{key}/classes"]
    assert classes.shape == want_classes.shape == (SIZE[1], SIZE[0])
    # Every surface in the same pixels (a few may flip where a ray grazes an edge).
    assert int(np.sum(classes != want_classes)) <= MOVED_PIXELS
    rgb = renders[f"{key}/rgb"].astype(np.float32)
    want = golden[f"{key}/rgb"].astype(np.float32)
    moved = np.abs(rgb - want) > 2e-3 + 2e-3 * np.abs(want)  # float16 keeps ~3 digits
    assert int(moved.sum()) <= MOVED_PIXELS, f"{int(moved.sum())} of {moved.size} values moved"


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        arrays = render_all(Path(tmp))
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(GOLDEN, **arrays)
    print(f"wrote {GOLDEN} ({GOLDEN.stat().st_size / 1024:.0f} KiB, {len(arrays) // 2} cases)")
