"""Synthetic driving videos with exact horizon labels (``horizon data synth``).

A sequence is planned from ``(seed, index)`` alone: frame size and intrinsics, a route with curves,
slopes and banking, a vehicle driving it (speed profile, lane keeping, suspension, vibration, a fixed
camera mount), a scene (road, walls, objects, silhouettes, light) and a camera model. Every frame is
ray cast (:mod:`horizon.data.synth_render`), developed (:mod:`horizon.data.synth_post`) and saved as
JPEG; its label is the geometric horizon of gravity, ``h ~ K^-T up`` with the exact K and camera
rotation (never the road's or the visible horizon).

Output: ``OUT/synth_s0000/frame_000000.jpg ...`` and ``labels.jsonl`` (:mod:`horizon.data.labels`,
source ``synth``). Per-frame ``extra``: ``roll_deg``/``pitch_deg`` (the camera's true pose),
``road_grade_deg``, ``road_bank_deg`` (at the vehicle), ``road_pitch_ahead_deg`` (the road's slope
50 m ahead), ``road_curvature_per_km``, ``visible_horizon_deg`` (elevation of the highest silhouette
straight ahead; 0 means the ground reaches the true horizon), ``speed_mps``, ``camera_height_m``,
``hfov_deg``, ``environment``, ``lighting``. A sequence is written into a temporary folder and
renamed when complete; existing complete sequences are kept (so a run can be resumed).

Sizes: ``WxH`` for a fixed size; ``mixed`` picks per sequence a KITTI-shaped 621x188 (10 fps) or a
16:9 640x360 (25/30 fps) frame, both at half resolution for training speed; ``mixed-full`` picks
1242x375 or 1280x720.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from horizon.data.labels import LABELS_FILE, DatasetError, FrameLabel, write_labels
from horizon.data.synth_camera import (
    CameraTrack,
    Route,
    rot_z,
    sample_intrinsics,
    sample_route,
    sample_track,
)
from horizon.data.synth_post import CameraModel, Developer, encode_jpeg, sample_camera_model
from horizon.data.synth_render import Renderer, RenderResult
from horizon.data.synth_scene import (
    Scene,
    SceneOptions,
    sample_environment,
    sample_road,
    sample_scene,
)
from horizon.data.synth_texture import detail_from_patch, list_texture_images, load_photo_patches

__all__ = [
    "SOURCE",
    "SequencePlan",
    "SynthError",
    "configure_parser",
    "draw_horizon",
    "encode_jpeg",
    "frame_label",
    "list_texture_images",
    "main",
    "parse_size",
    "plan_sequence",
    "render_dataset",
    "render_frames",
    "render_sequence",
    "run",
    "write_preview",
    "write_sequence",
]
from horizon.geometry import Horizon, horizon_from_up

SOURCE = "synth"
MIXED_SIZES = {
    "mixed": ((621, 188), (640, 360)),
    "mixed-full": ((1242, 375), (1280, 720)),
}
_CRUISE_MPS = {
    "urban": (3.0, 14.0),
    "suburban": (8.0, 17.0),
    "rural": (12.0, 25.0),
    "motorway": (22.0, 36.0),
}


class SynthError(DatasetError):
    """Bad arguments for the synthetic generator (the message names the option and value)."""


def parse_size(text: str) -> str | tuple[int, int]:
    """``"WxH"`` -> ``(W, H)``; ``"mixed"`` / ``"mixed-full"`` are returned as they are."""
    if text in MIXED_SIZES:
        return text
    try:
        w_text, h_text = text.lower().split("x")
        width, height = int(w_text), int(h_text)
    except ValueError:
        raise SynthError(
            f"--size {text!r}: expected WxH (e.g. 625x190), 'mixed' or 'mixed-full'"
        ) from None
    if not (16 <= width <= 8192 and 16 <= height <= 8192):
        raise SynthError(f"--size {text!r}: width and height must be within 16..8192")
    return width, height


def sequence_name(index: int) -> str:
    return f"synth_s{index:04d}"


@dataclass(frozen=True)
class SequencePlan:
    """Everything needed to render one sequence (a pure function of seed, index and options)."""

    name: str
    seed: int
    index: int
    fps: float
    route: Route
    track: CameraTrack
    scene: Scene
    camera: CameraModel

    @property
    def frames(self) -> int:
        return len(self.track.times)


def plan_sequence(
    index: int,
    frames: int,
    seed: int,
    size: str | tuple[int, int] = "mixed",
    options: SceneOptions | None = None,
    textures: Sequence[str] = (),
) -> SequencePlan:
    """Plan sequence ``index`` of the dataset with this ``seed`` (see the module docstring).

    Args:
        index: sequence number (its own random stream: ``default_rng([seed, index])``).
        frames: number of frames (>= 1).
        seed: dataset seed.
        size: ``(W, H)``, ``"mixed"`` or ``"mixed-full"``.
        options: scene switches (default: everything on).
        textures: photo files for appearance (from :func:`list_texture_images`).
    """
    if frames < 1:
        raise SynthError(f"--frames {frames}: must be at least 1")
    options = options or SceneOptions()
    rng = np.random.default_rng([seed, index])
    if isinstance(size, str):
        if size not in MIXED_SIZES:
            raise SynthError(f"size {size!r}: expected (W, H), 'mixed' or 'mixed-full'")
        kitti_like = bool(rng.random() < 0.5)
        width, height = MIXED_SIZES[size][0 if kitti_like else 1]
    else:
        width, height = size
        kitti_like = width / height > 2.5
    fps = 10.0 if kitti_like else float(rng.choice([25.0, 30.0, 15.0]))
    environment = sample_environment(rng, options)
    road = sample_road(rng, environment)
    route = sample_route(rng, relief=options.relief, motorway=environment == "motorway")
    intrinsics = sample_intrinsics(rng, width, height)
    cruise = float(rng.uniform(*_CRUISE_MPS[environment]))
    track = sample_track(
        rng, route, intrinsics, width, height, frames, fps, cruise, road.lane_centre(road.ego_lane)
    )
    duration = frames / fps
    s_range = (float(track.s[0]) - 20.0, float(track.s[-1]) + 300.0)
    texture_rng = np.random.default_rng([seed, index, 1])
    photos = tuple(load_photo_patches(textures, texture_rng, 6)) if textures else ()
    detail = tuple(detail_from_patch(p) for p in photos[:2])
    scene = sample_scene(
        rng,
        options,
        environment,
        road,
        s_range,
        duration,
        photos,
        detail,
        forward_azimuth=track.roads[0].heading,
        hood_probability=0.0 if kitti_like else 0.35,
    )
    camera = sample_camera_model(rng, options.post)
    return SequencePlan(sequence_name(index), seed, index, fps, route, track, scene, camera)


def frame_label(plan: SequencePlan, frame: int) -> FrameLabel:
    """The exact label of one frame: the horizon of the camera's up vector through its K."""
    track = plan.track
    up = track.up(frame)
    horizon = horizon_from_up(up, track.intrinsics, track.width, track.height)
    pose = track.pose(frame)
    road = track.roads[frame]
    heading = road.heading
    visible = max(
        [math.degrees(layer.elevation_at(heading)) for layer in plan.scene.silhouettes] + [0.0]
    )
    extra = {
        "roll_deg": pose.roll_deg,
        "pitch_deg": pose.pitch_deg,
        "road_grade_deg": math.degrees(math.atan(road.grade)),
        "road_bank_deg": math.degrees(math.atan(road.bank_slope)),
        "road_pitch_ahead_deg": math.degrees(math.atan(road.grade + road.curve * 50.0)),
        "road_curvature_per_km": road.kappa * 1000.0,
        "visible_horizon_deg": visible,
        "speed_mps": float(track.speed[frame]),
        "camera_height_m": track.camera_height,
        "hfov_deg": math.degrees(2 * math.atan(track.width / (2 * track.intrinsics.fx))),
        "environment": plan.scene.environment,
        "lighting": plan.scene.lighting.name,
    }
    return FrameLabel.from_geometry(
        image=f"frame_{frame:06d}.jpg",
        horizon=horizon,
        intrinsics=track.intrinsics,
        gravity=-up,
        sequence=plan.name,
        frame=frame,
        source=SOURCE,
        timestamp=float(track.times[frame]),
        extra=extra,
    )


def _image_motion(track: CameraTrack, frame: int) -> tuple[float, float]:
    """Pixel motion of the image centre over the last frame interval (from the camera's rotation)."""
    if frame == 0:
        return 0.0, 0.0
    prev = rot_z(track.roads[frame - 1].heading) @ track.rotations[frame - 1]
    cur = rot_z(track.roads[frame].heading) @ track.rotations[frame]
    v = cur.T @ (prev @ np.array([0.0, 0.0, 1.0]))
    k = track.intrinsics
    return float(k.fx * v[0] / v[2]), float(k.fy * v[1] / v[2])


def _developed(plan: SequencePlan) -> Iterator[tuple[np.ndarray, RenderResult]]:
    """Render and develop ``plan``'s frames one at a time: ``(rgb uint8 (H, W, 3), raw render)``."""
    renderer = Renderer(plan.track, plan.scene)
    developer = Developer(
        plan.camera,
        np.random.default_rng([plan.seed, plan.index, 2]),
        plan.track.width,
        plan.track.height,
    )
    for i in range(plan.frames):
        raw = renderer.render(i)
        yield developer.develop(raw.rgb, _image_motion(plan.track, i)), raw


def render_frames(plan: SequencePlan) -> list[tuple[np.ndarray, RenderResult]]:
    """Render and develop every frame in memory: ``[(rgb uint8 (H, W, 3), raw render), ...]``."""
    return list(_developed(plan))


def write_sequence(
    plan: SequencePlan, out_dir: str | os.PathLike[str], overwrite: bool = False
) -> Path:
    """Render ``plan`` into ``out_dir/<name>/`` (temporary folder, then rename); returns the folder."""
    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    target = root / plan.name
    if (target / LABELS_FILE).is_file() and not overwrite:
        return target
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".{plan.name}.", suffix=".tmp"))
    try:
        labels = []
        for i, (rgb, _raw) in enumerate(_developed(plan)):
            label = frame_label(plan, i)
            (tmp / label.image).write_bytes(encode_jpeg(rgb, plan.camera.jpeg_quality))
            labels.append(label)
        write_labels(tmp, labels)
        if target.exists():
            shutil.rmtree(target)
        os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


def render_sequence(
    out_dir: str | os.PathLike[str],
    index: int,
    frames: int,
    seed: int,
    size: str | tuple[int, int] = "mixed",
    options: SceneOptions | None = None,
    textures: Sequence[str] = (),
    overwrite: bool = False,
) -> Path:
    """Plan and write one sequence (see :func:`plan_sequence`); returns its folder."""
    plan = plan_sequence(index, frames, seed, size, options, textures)
    return write_sequence(plan, out_dir, overwrite)


def _render_job(
    job: tuple[str, int, int, int, str | tuple[int, int], SceneOptions, tuple[str, ...], bool],
) -> str:
    import cv2

    cv2.setNumThreads(1)
    out_dir, index, frames, seed, size, options, textures, overwrite = job
    return str(render_sequence(out_dir, index, frames, seed, size, options, textures, overwrite))


def render_dataset(
    out_dir: str | os.PathLike[str],
    sequences: int,
    frames: int,
    seed: int,
    size: str | tuple[int, int] = "mixed",
    workers: int = 1,
    texture_dirs: Sequence[str | os.PathLike[str]] = (),
    options: SceneOptions | None = None,
    overwrite: bool = False,
    progress: bool = False,
) -> list[Path]:
    """Render ``sequences`` sequences of ``frames`` frames into ``out_dir`` (deterministic per seed).

    The result does not depend on ``workers``: each sequence has its own random stream.

    Raises:
        SynthError: for non-positive counts; TextureError for unusable texture folders.
    """
    if sequences < 1:
        raise SynthError(f"--sequences {sequences}: must be at least 1")
    if workers < 1:
        raise SynthError(f"--workers {workers}: must be at least 1")
    textures = tuple(list_texture_images(texture_dirs))
    options = options or SceneOptions()
    jobs = [
        (str(out_dir), i, frames, seed, size, options, textures, overwrite)
        for i in range(sequences)
    ]
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    start = time.monotonic()
    done: list[Path] = []

    def report(path: str) -> None:
        done.append(Path(path))
        if progress:
            rate = len(done) * frames / max(time.monotonic() - start, 1e-9)
            print(
                f"{len(done)}/{sequences} {Path(path).name} ({rate:.1f} frames/s)", file=sys.stderr
            )

    if workers == 1:
        for job in jobs:
            report(_render_job(job))
    else:
        import multiprocessing

        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            for path in pool.imap(_render_job, jobs):
                report(path)
    return sorted(done)


# -- CLI -------------------------------------------------------------------------------------------
def configure_parser(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``horizon data synth`` to ``parser``."""
    parser.add_argument("--out", required=True, help="dataset folder (one sub-folder per sequence)")
    parser.add_argument(
        "--sequences", type=int, default=10, help="number of sequences (default 10)"
    )
    parser.add_argument("--frames", type=int, default=48, help="frames per sequence (default 48)")
    parser.add_argument("--seed", type=int, default=0, help="dataset seed: same seed, same bytes")
    parser.add_argument(
        "--size",
        default="mixed",
        help="WxH, or 'mixed' (621x188 KITTI-shaped or 640x360 16:9 per sequence), or 'mixed-full' "
        "(1242x375 or 1280x720); default mixed",
    )
    parser.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    parser.add_argument(
        "--textures",
        nargs="*",
        default=[],
        help="folders of photos (e.g. York Urban, KITTI image folders) used for surface appearance only",
    )
    parser.add_argument("--overwrite", action="store_true", help="re-render sequences that exist")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def run(args: argparse.Namespace) -> int:
    """Run ``horizon data synth`` with parsed ``args``; prints a one-line JSON summary."""
    size = parse_size(args.size)
    start = time.monotonic()
    paths = render_dataset(
        args.out,
        args.sequences,
        args.frames,
        args.seed,
        size,
        args.workers,
        args.textures,
        overwrite=args.overwrite,
        progress=not args.quiet,
    )
    seconds = time.monotonic() - start
    summary = {
        "out": str(args.out),
        "sequences": len(paths),
        "frames": len(paths) * args.frames,
        "seconds": round(seconds, 2),
        "size": args.size,
        "seed": args.seed,
    }
    print(json.dumps(summary))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point (``python -m horizon.data.synth ...``)."""
    parser = argparse.ArgumentParser(prog="horizon data synth", description=__doc__.split("\n")[0])
    configure_parser(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except (SynthError, ValueError) as exc:
        print(f"horizon data synth: {exc}", file=sys.stderr)
        return 2


def draw_horizon(
    rgb: np.ndarray, horizon: Horizon, color: tuple[int, int, int] = (0, 255, 0)
) -> np.ndarray:
    """A copy of an RGB frame with the horizon drawn (anti-aliased, 2 px)."""
    import cv2

    out = np.ascontiguousarray(rgb.copy())
    shift = 4
    p0 = (0, int(round(horizon.y_left * (1 << shift))))
    p1 = (int(round(horizon.width * (1 << shift))), int(round(horizon.y_right * (1 << shift))))
    cv2.line(out, p0, p1, color, 2, cv2.LINE_AA, shift)
    return out


def write_preview(
    path: str | os.PathLike[str],
    seed: int = 7,
    sequences: int = 8,
    tile_width: int = 320,
    textures: Sequence[str | os.PathLike[str]] = (),
    real_frames: Sequence[str | os.PathLike[str]] = (),
) -> Path:
    """A PNG grid of rendered frames (one per sequence, mixed sizes) with their labels drawn.

    Real photos given in ``real_frames`` are put in the first tiles (marked "real") for comparison.
    """
    import cv2

    images = tuple(list_texture_images(textures))
    tiles = []
    for p in real_frames:
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is None:
            raise SynthError(f"{p}: cannot be read as an image")
        tiles.append(("real", bgr[:, :, ::-1]))
    for index in range(sequences):
        plan = plan_sequence(index, 6, seed, "mixed", textures=images)
        frames = render_frames(plan)
        rgb, _ = frames[-1]
        tiles.append(
            (
                f"{plan.scene.environment}/{plan.scene.lighting.name}",
                draw_horizon(rgb, frame_label(plan, plan.frames - 1).horizon),
            )
        )
    resized = []
    for caption, tile in tiles:
        h = int(round(tile.shape[0] * tile_width / tile.shape[1]))
        small = cv2.resize(tile, (tile_width, h), interpolation=cv2.INTER_AREA)
        small = np.ascontiguousarray(small)
        cv2.putText(
            small, caption, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 0), 1, cv2.LINE_AA
        )
        resized.append(small)
    cols = 2
    rows = [resized[k : k + cols] for k in range(0, len(resized), cols)]
    gap = 4
    heights = [max(t.shape[0] for t in row) for row in rows]
    grid = np.zeros((sum(heights) + gap * len(rows), cols * (tile_width + gap), 3), dtype=np.uint8)
    y = 0
    for row, row_h in zip(rows, heights, strict=True):
        for c, tile in enumerate(row):
            y0 = y + (row_h - tile.shape[0]) // 2
            x0 = c * (tile_width + gap)
            grid[y0 : y0 + tile.shape[0], x0 : x0 + tile_width] = tile
        y += row_h + gap
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    from PIL import Image

    # A 256-colour palette keeps the committed PNG at a few hundred KB.
    Image.fromarray(grid).quantize(colors=256, dither=Image.Dither.NONE).save(out, optimize=True)
    return out


if __name__ == "__main__":
    sys.exit(main())
