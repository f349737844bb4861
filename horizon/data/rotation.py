"""Virtual camera rotation: new views of a real frame from a camera turned about its centre.

A camera rotated by ``dR`` (directions map ``d' = dR d``) sees the image warped by the homography
``H = K dR K^-1``; its up vector is ``dR up`` and its horizon ``h' = H^-T h`` (exact: no depth is
needed for a pure rotation). Pixels that come from outside the original frame are filled (reflect,
edge, black or grey, varied so a model cannot learn one border) and the largest axis-aligned box of
real content is recorded in the label's ``valid`` field.

Rotations are built from (roll, pitch, yaw) in degrees with the signs of :mod:`horizon.geometry`:
applied to a level camera, ``camera_rotation(r, p)`` gives exactly ``Pose(r, p)``.

Trajectories (:func:`sample_trajectory`) are smooth, realistic pitch/roll paths: a slow drift
(Gaussian-smoothed noise), banking episodes (smooth roll bumps), and vibration (small, fast, pitch-heavy).
Mode ``imu`` instead replays a real camera's measured motion (:func:`motion_rotations` of the up
vectors of a recorded drive, e.g. a KITTI drive's OXTS packets): the rotation taking its up vector
at a segment's first frame to its up vector at each later frame, without yaw.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from horizon.data.labels import (
    DatasetError,
    FrameLabel,
    building_dataset,
    find_sequences,
    read_labels,
    write_labels,
)
from horizon.geometry import GeometryError, Horizon

FloatArray = npt.NDArray[np.float64]
UInt8Image = npt.NDArray[np.uint8]

FILL_MODES = ("reflect", "edge", "black", "grey")
_BORDER = {
    "reflect": (cv2.BORDER_REFLECT_101, 0),
    "edge": (cv2.BORDER_REPLICATE, 0),
    "black": (cv2.BORDER_CONSTANT, 0),
    "grey": (cv2.BORDER_CONSTANT, 127),
}


class RotationError(DatasetError):
    """Invalid rotation input (unknown fill mode, a rotation that makes the horizon vertical)."""


def camera_rotation(roll_deg: float, pitch_deg: float, yaw_deg: float = 0.0) -> FloatArray:
    """``dR = Rz(-roll) Rx(-pitch) Ry(yaw)`` in the camera frame (x right, y down, z forward).

    The minus signs make the rotation match the pose conventions: a level camera rotated by
    ``camera_rotation(r, p)`` has ``up == Pose(r, p).up()``. Yaw > 0 turns the camera to the right.
    """
    r, p, y = (math.radians(v) for v in (roll_deg, pitch_deg, yaw_deg))
    cr, sr = math.cos(-r), math.sin(-r)
    cp, sp = math.cos(-p), math.sin(-p)
    cy, sy = math.cos(y), math.sin(y)
    rz = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    return np.asarray(rz @ rx @ ry, dtype=np.float64)


def rotation_homography(k: npt.ArrayLike, rotation: npt.ArrayLike) -> FloatArray:
    """``H = K dR K^-1``: maps pixels (corner convention) of the original view into the rotated view."""
    km = np.asarray(k, dtype=np.float64).reshape(3, 3)
    return km @ np.asarray(rotation, dtype=np.float64).reshape(3, 3) @ np.linalg.inv(km)


def transform_line(line: npt.ArrayLike, homography: npt.ArrayLike) -> FloatArray:
    """``h' = H^-T h``: the image of a line under a point homography ``x' = H x``."""
    h = np.asarray(homography, dtype=np.float64).reshape(3, 3)
    return np.asarray(
        np.linalg.solve(h.T, np.asarray(line, dtype=np.float64).reshape(3)), dtype=np.float64
    )


def transform_horizon(
    horizon: Horizon,
    homography: npt.ArrayLike,
    width: float | None = None,
    height: float | None = None,
) -> Horizon:
    """The horizon after warping its image by ``homography`` into a ``width x height`` canvas."""
    w = horizon.width if width is None else width
    hh = horizon.height if height is None else height
    try:
        return Horizon.from_line(transform_line(horizon.line(), homography), w, hh)
    except GeometryError as exc:
        raise RotationError(f"the warped horizon is vertical or degenerate: {exc}") from exc


def _centre_convention(homography: FloatArray) -> FloatArray:
    """The same map in OpenCV's pixel-centre coordinates (ours put the origin at the corner)."""
    to_corner = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]])
    to_centre = np.array([[1.0, 0.0, -0.5], [0.0, 1.0, -0.5], [0.0, 0.0, 1.0]])
    return np.asarray(to_centre @ homography @ to_corner, dtype=np.float64)


def warp_image(
    image: UInt8Image,
    homography: npt.ArrayLike,
    size: tuple[int, int] | None = None,
    fill: str = "reflect",
) -> UInt8Image:
    """Warp ``image`` by ``homography`` (corner convention) into ``size = (width, height)``."""
    if fill not in _BORDER:
        raise RotationError(f"unknown fill mode {fill!r} (expected one of {FILL_MODES})")
    border, value = _BORDER[fill]
    h = _centre_convention(np.asarray(homography, dtype=np.float64).reshape(3, 3))
    width, height = size or (image.shape[1], image.shape[0])
    return np.asarray(
        cv2.warpPerspective(
            image,
            h,
            (int(width), int(height)),
            flags=cv2.INTER_LINEAR,
            borderMode=border,
            borderValue=(value, value, value),
        ),
        dtype=np.uint8,
    )


def valid_box(
    homography: npt.ArrayLike,
    src_box: tuple[float, float, float, float],
    dst_size: tuple[float, float],
) -> tuple[float, float, float, float]:
    """An axis-aligned box ``(x0, y0, x1, y1)`` inside the warped ``src_box`` (and the canvas).

    Exact for warps that keep the box's edges within 45 degrees of their directions (every rotation
    this module makes): each side of the result lies inside the corresponding warped edge.
    """
    h = np.asarray(homography, dtype=np.float64).reshape(3, 3)
    a, b, c, d = src_box
    corners = np.array([[a, b, 1], [c, b, 1], [c, d, 1], [a, d, 1]], dtype=np.float64).T
    mapped = h @ corners
    xs, ys = mapped[0] / mapped[2], mapped[1] / mapped[2]  # TL, TR, BR, BL
    x0 = max(xs[0], xs[3], 0.0)
    x1 = min(xs[1], xs[2], float(dst_size[0]))
    y0 = max(ys[0], ys[1], 0.0)
    y1 = min(ys[2], ys[3], float(dst_size[1]))
    if x1 <= x0 or y1 <= y0:
        return (0.0, 0.0, 0.0, 0.0)
    return (float(x0), float(y0), float(x1), float(y1))


def rotate_label(label: FrameLabel, rotation: npt.ArrayLike, **changes: object) -> FrameLabel:
    """The label of ``label``'s frame seen by the camera rotated by ``rotation`` (same K and size).

    The line is mapped exactly (``h' = H^-T h``) and gravity rotated (``g' = dR g``); ``valid`` is the
    real-content box. Extra keyword arguments replace fields (e.g. ``image``, ``sequence``, ``frame``).
    """
    dr = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
    h = rotation_homography(label.K, dr)
    horizon = transform_horizon(label.horizon, h)
    gravity = dr @ np.asarray(label.gravity, dtype=np.float64)
    src = label.valid if label.valid is not None else (0.0, 0.0, label.width, label.height)
    box = valid_box(h, src, (label.width, label.height))
    return replace(
        label,
        y_left=horizon.y_left,
        y_right=horizon.y_right,
        gravity=(float(gravity[0]), float(gravity[1]), float(gravity[2])),
        valid=box,
        **changes,  # type: ignore[arg-type]
    )


# -- trajectories ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrajectoryConfig:
    """Amplitudes (degrees) and time scales (frames) of a virtual-rotation trajectory.

    Attributes:
        offset_roll_deg, offset_pitch_deg: half-range of a constant offset (uniform), e.g. a mount error.
        drift_roll_deg, drift_pitch_deg: standard deviation of the slow drift (smoothed noise).
        drift_frames: its smoothing length.
        bank_roll_deg: peak roll of banking episodes; bank_frames: their typical length.
        vibration_roll_deg, vibration_pitch_deg: standard deviation of the fast vibration.
        vibration_frames: its smoothing length (a few frames: suspension, not white noise).
        yaw_deg: standard deviation of a slow yaw wander.
    """

    offset_roll_deg: float = 8.0
    offset_pitch_deg: float = 6.0
    drift_roll_deg: float = 1.5
    drift_pitch_deg: float = 1.0
    drift_frames: float = 60.0
    bank_roll_deg: float = 4.0
    bank_frames: float = 80.0
    vibration_roll_deg: float = 0.15
    vibration_pitch_deg: float = 0.35
    vibration_frames: float = 2.0
    yaw_deg: float = 1.5


# Sequences from stills and on-the-fly clips: wide coverage of roll and pitch.
SEQUENCE = TrajectoryConfig()
# A re-mounted dashcam: a fixed mount error of up to +-8 deg roll and pitch, slow drift, mild vibration.
REMOUNT = TrajectoryConfig(
    offset_roll_deg=8.0,
    offset_pitch_deg=8.0,
    drift_roll_deg=0.7,
    drift_pitch_deg=0.7,
    drift_frames=100.0,
    bank_roll_deg=0.0,
    vibration_roll_deg=0.05,
    vibration_pitch_deg=0.1,
    yaw_deg=0.0,
)


def _smooth_noise(rng: np.random.Generator, n: int, sigma: float, frames: float) -> FloatArray:
    if sigma == 0.0 or n == 0:
        return np.zeros(n)
    width = max(1, int(round(3 * frames)))
    kernel = np.exp(-0.5 * (np.arange(-width, width + 1) / max(frames, 1e-6)) ** 2)
    kernel /= np.sqrt((kernel**2).sum())
    raw = rng.normal(0.0, sigma, n + 2 * width)
    return np.convolve(raw, kernel, mode="valid")[:n]


def _banking(rng: np.random.Generator, n: int, peak: float, frames: float) -> FloatArray:
    out = np.zeros(n)
    if peak == 0.0 or n == 0:
        return out
    t = 0.0
    while t < n:
        length = rng.uniform(0.5, 1.5) * frames
        start = t + rng.uniform(0.0, 1.0) * frames
        amplitude = rng.uniform(-peak, peak)
        idx = np.arange(n)
        phase = (idx - start) / length
        inside = (phase >= 0) & (phase <= 1)
        out[inside] += amplitude * np.sin(np.pi * phase[inside]) ** 2
        t = start + length
    return out


def sample_trajectory(
    rng: np.random.Generator, n_frames: int, config: TrajectoryConfig = SEQUENCE
) -> FloatArray:
    """``(n_frames, 3)`` roll, pitch, yaw in degrees: offset + drift + banking + vibration."""
    roll = (
        rng.uniform(-1, 1) * config.offset_roll_deg
        + _smooth_noise(rng, n_frames, config.drift_roll_deg, config.drift_frames)
        + _banking(rng, n_frames, config.bank_roll_deg, config.bank_frames)
        + _smooth_noise(rng, n_frames, config.vibration_roll_deg, config.vibration_frames)
    )
    pitch = (
        rng.uniform(-1, 1) * config.offset_pitch_deg
        + _smooth_noise(rng, n_frames, config.drift_pitch_deg, config.drift_frames)
        + _smooth_noise(rng, n_frames, config.vibration_pitch_deg, config.vibration_frames)
    )
    yaw = _smooth_noise(rng, n_frames, config.yaw_deg, config.drift_frames)
    return np.stack([roll, pitch, yaw], axis=1)


def sample_fill(rng: np.random.Generator) -> str:
    """A border fill mode, uniformly over :data:`FILL_MODES`."""
    return FILL_MODES[int(rng.integers(len(FILL_MODES)))]


def minimal_rotation(a: npt.ArrayLike, b: npt.ArrayLike) -> FloatArray:
    """The smallest rotation taking unit direction ``a`` to ``b`` (about the axis ``a x b``).

    Raises:
        RotationError: for opposite directions (no unique smallest rotation).
    """
    u = np.asarray(a, dtype=np.float64).reshape(3)
    v = np.asarray(b, dtype=np.float64).reshape(3)
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    axis = np.cross(u, v)
    sine, cosine = float(np.linalg.norm(axis)), float(u @ v)
    if sine < 1e-12:
        if cosine > 0:
            return np.eye(3)
        raise RotationError("opposite directions have no unique smallest rotation")
    k = axis / sine
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.asarray(np.eye(3) + sine * cross + (1.0 - cosine) * cross @ cross, dtype=np.float64)


def motion_rotations(ups: npt.ArrayLike) -> FloatArray:
    """``(N, 3, 3)``: for a camera whose up vector was ``ups[t]`` at frame ``t``, the rotations
    taking ``ups[0]`` to each ``ups[t]``: its roll and pitch motion since frame 0, yaw left out (a
    turning car's yaw would sweep a still frame out of view without moving its horizon)."""
    array = np.asarray(ups, dtype=np.float64).reshape(-1, 3)
    return np.stack([minimal_rotation(array[0], up) for up in array])


# -- writing rotated datasets (``horizon data rotate``) -------------------------------------------
MODES = {"sequence": SEQUENCE, "remount": REMOUNT}
IMU_MODE = "imu"  # a recorded camera's motion instead of a sampled trajectory


def rotate_sequence(
    labels: Sequence[FrameLabel],
    folder: Path,
    out_dir: Path,
    name: str,
    rng: np.random.Generator,
    config: TrajectoryConfig,
    length: int,
    fill: str | None,
    source_suffix: str,
    motion: FloatArray | None = None,
    motion_start: int = 0,
) -> int:
    """Write one rotated sequence: a still repeated ``length`` times, or the frames in order.

    With ``motion`` (a recorded camera's up vectors, ``(N, 3)``) the frames replay its motion from
    frame ``motion_start`` on (:func:`motion_rotations`) instead of a sampled trajectory.
    """
    frames = [labels[0]] * length if len(labels) == 1 else list(labels)
    extras: list[dict[str, object]]
    if motion is None:
        trajectory = sample_trajectory(rng, len(frames), config)
        rotations = [camera_rotation(*(float(a) for a in angles)) for angles in trajectory]
        extras = [{"rotation_deg": [round(float(a), 6) for a in angles]} for angles in trajectory]
    else:
        segment = motion[motion_start : motion_start + len(frames)]
        if len(segment) < len(frames):
            raise RotationError(
                f"{name}: the motion has {len(motion)} frames; {len(frames)} from frame "
                f"{motion_start} do not fit"
            )
        rotations = list(motion_rotations(segment))
        extras = [{"motion_frame": motion_start + t} for t in range(len(frames))]
    fill_mode = fill or sample_fill(rng)
    out_dir.mkdir(parents=True)
    written = []
    images: dict[str, UInt8Image] = {}
    for t, (label, dr, moved) in enumerate(zip(frames, rotations, extras, strict=True)):
        if label.image not in images:
            decoded = cv2.imread(str(folder / label.image), cv2.IMREAD_COLOR)
            if decoded is None:
                raise DatasetError(f"{folder / label.image}: missing or undecodable image")
            images = {label.image: np.asarray(decoded, dtype=np.uint8)}
        image = images[label.image]
        warped = warp_image(image, rotation_homography(label.K, dr), fill=fill_mode)
        suffix = Path(label.image).suffix.lower()
        out_name = f"{t:06d}{'.jpg' if suffix in ('.jpg', '.jpeg') else '.png'}"
        params = [cv2.IMWRITE_JPEG_QUALITY, 95] if out_name.endswith(".jpg") else []
        if not cv2.imwrite(str(out_dir / out_name), warped, params):
            raise DatasetError(f"{out_dir / out_name}: cannot write image")
        extra = dict(label.extra)
        extra.update(
            {
                **moved,
                "fill": fill_mode,
                "source_sequence": label.sequence,
                "source_image": label.image,
            }
        )
        written.append(
            rotate_label(
                label,
                dr,
                image=out_name,
                sequence=name,
                frame=t,
                source=label.source + source_suffix,
                extra=extra,
            )
        )
    write_labels(out_dir, written)
    return len(written)


def build_rotated(
    src: Path,
    out: Path,
    mode: str,
    seed: int,
    copies: int = 1,
    length: int = 100,
    fill: str | None = None,
    log: Callable[[str], None] = print,
    motion: npt.ArrayLike | None = None,
) -> dict[str, int]:
    """Write ``copies`` rotated versions of every sequence under ``src`` to ``out`` (atomically).

    ``mode`` ``sequence`` draws wide, moving rotations (stills become ``length``-frame sequences);
    ``remount`` draws a fixed mount error (up to +-8 deg roll and pitch) plus slow drift; ``imu``
    replays ``motion``, a recorded camera's up vectors ``(N, 3)``: copy ``c`` of ``copies`` replays
    the segment starting at ``round(c * (N - n) / (copies - 1))`` for an ``n``-frame sequence, so
    the copies spread evenly over the recording.
    """
    if mode not in (*MODES, IMU_MODE):
        raise RotationError(f"unknown mode {mode!r} (expected one of {[*MODES, IMU_MODE]})")
    if (mode == IMU_MODE) != (motion is not None):
        raise RotationError(f"mode {IMU_MODE!r} needs a recorded motion, and only it takes one")
    if fill is not None and fill not in FILL_MODES:
        raise RotationError(f"unknown fill mode {fill!r} (expected one of {FILL_MODES})")
    ups = None if motion is None else np.asarray(motion, dtype=np.float64).reshape(-1, 3)
    sequences = find_sequences(src)
    written: dict[str, int] = {}
    tag = {"sequence": "rot", "remount": "mount", IMU_MODE: "imu"}[mode]
    with building_dataset(out) as tmp:
        for index, folder in enumerate(sequences):
            labels = read_labels(folder)
            n = length if len(labels) == 1 else len(labels)
            for copy in range(copies):
                rng = np.random.default_rng([seed, index, copy])
                # the folder's name: unique under src, where two sources' sequence names may not be
                name = f"{folder.name}_{tag}{copy:02d}"
                start = 0
                if ups is not None and copies > 1:
                    start = round(copy * max(len(ups) - n, 0) / (copies - 1))
                written[name] = rotate_sequence(
                    labels,
                    folder,
                    tmp / name,
                    name,
                    rng,
                    MODES.get(mode, SEQUENCE),
                    length,
                    fill,
                    f"+{mode}",
                    motion=ups,
                    motion_start=start,
                )
    log(f"wrote {len(written)} sequence(s), {sum(written.values())} frames ({mode} mode), to {out}")
    return written


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--src", type=Path, required=True, help="label-format dataset to rotate")
    parser.add_argument("--out", type=Path, required=True, help="output dataset folder")
    parser.add_argument("--mode", choices=[*MODES, IMU_MODE], default="sequence")
    parser.add_argument(
        "--motion-from",
        type=Path,
        default=None,
        help="mode imu: a KITTI raw drive folder whose OXTS packets give the motion "
        "(its date's calibration in the folder above)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--copies", type=int, default=1, help="rotated versions per sequence")
    parser.add_argument("--length", type=int, default=100, help="frames made from each still")
    parser.add_argument(
        "--fill", choices=FILL_MODES, default=None, help="default: random per sequence"
    )


def run(args: argparse.Namespace) -> int:
    if args.copies < 1 or args.length < 1:
        raise RotationError("--copies and --length must be >= 1")
    motion = None
    if args.motion_from is not None:
        from horizon.data.kitti import drive_up_vectors

        motion = drive_up_vectors(args.motion_from)
    build_rotated(
        args.src, args.out, args.mode, args.seed, args.copies, args.length, args.fill, motion=motion
    )
    return 0
