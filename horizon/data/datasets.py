"""Training clips and whole evaluation sequences from label-format datasets.

Training (:class:`ClipDataset`): non-overlapping clips of ``S`` consecutive frames from every source,
mixed by weight, each clip fitted to the network input with :func:`horizon.imaging.apply_fit` (the
service's pixel op) and augmented consistently within the clip. A ``rotate:`` source turns its
frames into virtually rotated sequences on the fly (:mod:`horizon.data.rotation`): stills become
clips of ``S`` rotated views, multi-frame sequences stay true video seen through a slowly moving
rotation.

Evaluation (:func:`iter_eval_sequences`): every sequence whole, in order, with the
:class:`~horizon.geometry.ImageFit` of each frame so predictions map back to the original image.

Labels in the input canvas use the normalised form of :mod:`horizon.geometry` (``offset``, ``slope``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import torch
from torch.utils.data import Dataset

from horizon.data import rotation
from horizon.data.augment import PAPER, AugmentConfig, ClipAugmentation, sample_augmentation
from horizon.data.labels import DatasetError, FrameLabel, find_sequences, read_labels
from horizon.geometry import Horizon, ImageFit, Intrinsics
from horizon.imaging import InputShape, apply_fit

FloatArray = npt.NDArray[np.float64]
UInt8Image = npt.NDArray[np.uint8]

# On-the-fly rotation: a per-clip offset of up to +-10 deg roll, +-8 deg pitch, +-2 deg yaw (the
# range that trained well in the first probe) plus within-clip drift and vibration.
CLIP_TRAJECTORY = rotation.TrajectoryConfig(
    offset_roll_deg=10.0,
    offset_pitch_deg=8.0,
    drift_roll_deg=1.0,
    drift_pitch_deg=0.7,
    drift_frames=30.0,
    bank_roll_deg=2.0,
    bank_frames=40.0,
    yaw_deg=1.0,
)


# A replayed recording's clip also gets one fixed mount error, drawn per clip up to these angles
# (roll, pitch, yaw in degrees): the unseen camera and mount of a user's dashcam.
MOUNT_DEG = (8.0, 8.0, 2.0)
PREFIXES = ("rotate:", "imu:")


@dataclass(frozen=True)
class DataSpec:
    """One training source: a label-format dataset folder, its mixing weight, and its motion.

    ``rotate`` sources see each clip through a sampled camera trajectory; ``imu`` sources replay a
    window of a recorded camera's roll and pitch (OXTS, given to :class:`ClipDataset` as
    ``motions``) after a fixed random mount error per clip. Either turns stills into clips.
    """

    path: Path
    weight: float = 1.0
    rotate: bool = False
    imu: bool = False

    @property
    def moves(self) -> bool:
        """Whether the source gets virtual camera motion (so stills become clips)."""
        return self.rotate or self.imu

    def __str__(self) -> str:
        prefix = "imu:" if self.imu else "rotate:" if self.rotate else ""
        return f"{prefix}{self.path}:{self.weight:g}"


def parse_spec(text: str) -> DataSpec:
    """Parse ``PATH[:weight]``, ``rotate:PATH[:weight]`` or ``imu:PATH[:weight]``.

    Raises:
        DatasetError: when the weight is not a positive number.
    """
    prefix = next((p for p in PREFIXES if text.startswith(p)), "")
    body = text[len(prefix) :]
    weight = 1.0
    head, sep, tail = body.rpartition(":")
    if sep and head:
        try:
            weight = float(tail)
            body = head
        except ValueError:
            pass  # a ':' inside the path
    if not body:
        raise DatasetError(f"data spec {text!r}: no path")
    if not (math.isfinite(weight) and weight > 0):
        raise DatasetError(f"data spec {text!r}: weight must be a positive number, got {weight}")
    return DataSpec(Path(body), weight, rotate=prefix == "rotate:", imu=prefix == "imu:")


def recorded_runs(labels: Sequence[FrameLabel]) -> list[tuple[FrameLabel, ...]]:
    """Split a sequence's frames where the recording has a gap.

    A frame follows the one before it when its recorded frame number (``extra["kitti_frame"]``,
    else the label's ``frame``) is one more: KITTI stills placed at their raw drive and frame sit
    far apart in one folder, and no clip may pretend they were filmed in a row.
    """
    runs: list[list[FrameLabel]] = []
    previous: int | None = None
    for label in labels:
        recorded = label.extra.get("kitti_frame", label.frame)
        number = int(recorded) if isinstance(recorded, int | float | str) else label.frame
        if previous is None or number != previous + 1:
            runs.append([])
        runs[-1].append(label)
        previous = number
    return [tuple(run) for run in runs]


def load_rgb(path: Path) -> UInt8Image:
    """Decode a JPEG/PNG with OpenCV into RGB uint8 (H, W, 3)."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DatasetError(f"{path}: missing or undecodable image")
    return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2RGB), dtype=np.uint8)


def _up(label: FrameLabel) -> FloatArray:
    g = np.asarray(label.gravity, dtype=np.float64)
    return -g / np.linalg.norm(g)


def _fit_mode(fit: str) -> str:
    return "resize" if fit == "stretch" else fit


@dataclass(frozen=True)
class _Sequence:
    folder: Path
    labels: tuple[FrameLabel, ...]


@dataclass(frozen=True)
class _Clip:
    spec: int
    sequence: int
    start: int  # first frame; for stills (one-frame sequences) always 0


def render_frame(
    image: UInt8Image,
    label: FrameLabel,
    fit: ImageFit,
    rotation_matrix: FloatArray | None,
    fill: str,
    augmentation: ClipAugmentation | None,
    pad_value: int,
) -> tuple[UInt8Image, Horizon, FloatArray]:
    """One frame fitted to the canvas: optional virtual rotation, fit, then augmentation.

    Returns:
        The RGB canvas (H, W, 3), the horizon in it, and the unit up vector (camera frame).
    """
    horizon, k, up = label.horizon, label.intrinsics, _up(label)
    total = np.eye(3)
    if rotation_matrix is not None:
        h_rot = rotation.rotation_homography(k.matrix(), rotation_matrix)
        horizon = rotation.transform_horizon(horizon, h_rot)
        up = rotation_matrix @ up
        total = h_rot
    fit_matrix = np.array(
        [[fit.scale_x, 0.0, fit.pad_left], [0.0, fit.scale_y, fit.pad_top], [0.0, 0.0, 1.0]]
    )
    horizon, k = fit.forward(horizon), fit.forward_intrinsics(k)
    total = fit_matrix @ total
    canvas_to_content = fit_matrix
    if augmentation is not None and augmentation.is_geometric:
        a = augmentation.matrix(k)
        horizon, k, up = augmentation.apply_label(horizon, k, up)
        total = a @ total
        canvas_to_content = a @ fit_matrix
    width, height = int(fit.dst_width), int(fit.dst_height)
    if np.allclose(total, fit_matrix):
        canvas = apply_fit(image, fit, pad_value)
        if augmentation is None:
            return canvas, horizon, up
    else:
        canvas = _warp_into_canvas(image, total, (width, height), fill, fit)
    if augmentation is not None:
        canvas = augmentation.apply_pixels(canvas)
    _paint_outside(canvas, canvas_to_content, (fit.src_width, fit.src_height), pad_value)
    return canvas, horizon, up


def _warp_into_canvas(
    image: UInt8Image, total: FloatArray, size: tuple[int, int], fill: str, fit: ImageFit
) -> UInt8Image:
    # Shrink with area averaging first (as apply_fit does) so the warp does not alias.
    src = image
    matrix = total
    scale = min(fit.scale_x, fit.scale_y)
    if scale < 0.9:
        h0, w0 = image.shape[:2]
        pre_w = max(1, int(round(w0 * fit.scale_x)))
        pre_h = max(1, int(round(h0 * fit.scale_y)))
        src = np.asarray(
            cv2.resize(image, (pre_w, pre_h), interpolation=cv2.INTER_AREA), dtype=np.uint8
        )
        matrix = total @ np.diag([w0 / pre_w, h0 / pre_h, 1.0])
    return rotation.warp_image(src, matrix, size, fill)


def _paint_outside(
    canvas: UInt8Image, content_map: FloatArray, src_size: tuple[float, float], pad_value: int
) -> None:
    """Set canvas pixels outside the mapped frame rectangle (letterbox bars, shifted-in areas)."""
    height, width = canvas.shape[:2]
    w, h = src_size
    corners = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], dtype=np.float64).T
    mapped = content_map @ corners
    pts = (mapped[:2] / mapped[2]).T
    if (
        pts[:, 0].min() <= 0.0
        and pts[:, 1].min() <= 0.0
        and pts[:, 0].max() >= width
        and pts[:, 1].max() >= height
        and np.allclose(content_map[0, 1], 0.0)
        and np.allclose(content_map[1, 0], 0.0)
    ):
        return  # axis-aligned and covering the whole canvas
    mask = np.zeros((height, width), dtype=np.uint8)
    shift = 4  # sub-pixel vertices for fillConvexPoly
    vertices = np.round((pts - 0.5) * (1 << shift)).astype(np.int32)
    cv2.fillConvexPoly(mask, vertices, 1, lineType=cv2.LINE_8, shift=shift)
    canvas[mask == 0] = pad_value


class ClipDataset(Dataset[dict[str, Any]]):
    """Clips of ``clip_length`` consecutive frames, mixed from ``specs`` by weight.

    Each item is a dict: ``frames`` uint8 (S, 3, H, W) RGB; ``offset``, ``slope`` float32 (S,) in the
    input canvas; ``up`` float32 (S, 3); ``source`` and ``sequence`` strings. Clips within an epoch
    do not overlap (unless a source's weight asks for more clips than it has: then its clips repeat,
    each with its own rotation and augmentation); :meth:`set_epoch` redraws the mix, the clip
    phases, the rotations and the augmentations deterministically from ``seed``.

    Args:
        specs: the sources (see :func:`parse_spec`).
        clip_length: S, frames per clip.
        input_width, input_height: the network input canvas.
        fit: ``letterbox`` or ``resize`` (``stretch``), as :meth:`ImageFit.create`.
        augment: apply the paper's augmentations (one draw per clip).
        seed: base seed.
        clips_per_epoch: clips per epoch (default: the sources' natural clip count).
        pad_value: the letterbox bar value (the service uses the same).
        augment_config: augmentation ranges.
        cache_mb: decoded frames kept in memory per process (decoding dominates the loader's
            time); frames beyond the budget are decoded each time. 0 disables the cache.
        motions: recorded cameras' up vectors, each ``(N, 3)`` (e.g.
            :func:`horizon.data.kitti.drive_up_vectors`), that ``imu`` sources replay.
        mount_deg: an ``imu`` clip's fixed mount error is drawn uniformly within +- these
            (roll, pitch, yaw) degrees.
        input_shape: content-shaped training (issue 31): each clip runs at the shape its first
            frame chooses under this rule (:meth:`~horizon.imaging.InputShape.choose`, frames of
            that size stretched into it, others letterboxed), not on the ``input_width x
            input_height`` canvas, and the epoch's clips come in batches of ``batch_size`` clips
            of one shape (a model's batch is one tensor): read them in order
            (:meth:`shape_of` gives a clip's shape).
        batch_size: the batch size, with ``input_shape``.

    Raises:
        DatasetError: for an empty or clip-less source, or an ``imu`` source without a recorded
            motion of at least ``clip_length`` frames.
    """

    def __init__(
        self,
        specs: list[DataSpec],
        clip_length: int,
        input_width: int,
        input_height: int,
        fit: str = "letterbox",
        augment: bool = True,
        seed: int = 0,
        clips_per_epoch: int | None = None,
        pad_value: int = 127,
        augment_config: AugmentConfig = PAPER,
        cache_mb: float = 512.0,
        motions: Sequence[npt.ArrayLike] = (),
        mount_deg: tuple[float, float, float] = MOUNT_DEG,
        input_shape: InputShape | None = None,
        batch_size: int = 1,
    ) -> None:
        if clip_length < 1:
            raise DatasetError(f"clip_length must be >= 1, got {clip_length}")
        if not specs:
            raise DatasetError("no data specs given")
        self.specs = list(specs)
        self.clip_length = clip_length
        self.input_width, self.input_height = int(input_width), int(input_height)
        self.fit = _fit_mode(fit)
        ImageFit.create(self.fit, 1, 1, self.input_width, self.input_height)  # validates the mode
        self.augment = augment
        self.seed = seed
        self.pad_value = pad_value
        self.augment_config = augment_config
        self.cache_bytes = int(cache_mb * 2**20)
        self.motions = [np.asarray(m, dtype=np.float64).reshape(-1, 3) for m in motions]
        self.motions = [m for m in self.motions if len(m) >= clip_length]
        self.mount_deg = tuple(float(a) for a in mount_deg)
        self.input_shape = input_shape
        self.batch_size = int(batch_size)
        if self.batch_size < 1:
            raise DatasetError(f"batch_size must be >= 1, got {batch_size}")
        if any(spec.imu for spec in specs) and not self.motions:
            raise DatasetError(
                f"an imu: source needs a recorded motion of at least {clip_length} frames "
                f"(got {len(motions)} motion(s), none long enough): pass --motion-from DRIVE"
            )
        self._cache: dict[Path, UInt8Image] = {}
        self._cached_bytes = 0
        self.sequences: list[list[_Sequence]] = []
        self.natural: list[list[_Clip]] = []
        for index, spec in enumerate(self.specs):
            seqs = self._sequences(spec)
            self.sequences.append(seqs)
            clips = self._natural_clips(index, spec, seqs)
            if not clips:
                longest = max(len(s.labels) for s in seqs)
                raise DatasetError(
                    f"{spec.path}: no sequence has {clip_length} frames (longest: {longest}); "
                    f"use 'rotate:{spec.path}' to make sequences from stills"
                )
            self.natural.append(clips)
        total = sum(len(c) for c in self.natural)
        self.clips_per_epoch = int(clips_per_epoch) if clips_per_epoch else total
        self.epoch = 0
        self.items: list[tuple[_Clip, int]] = []
        self.set_epoch(0)

    def _sequences(self, spec: DataSpec) -> list[_Sequence]:
        """The spec's sequences, split at gaps in the recording; for a moving source, a piece
        shorter than a clip becomes stills (one sequence per frame)."""
        out = []
        for folder in find_sequences(spec.path):
            for run in recorded_runs(read_labels(folder)):
                if spec.moves and 1 < len(run) < self.clip_length:
                    out += [_Sequence(folder, (label,)) for label in run]
                else:
                    out.append(_Sequence(folder, run))
        return out

    def _natural_clips(self, index: int, spec: DataSpec, seqs: list[_Sequence]) -> list[_Clip]:
        clips = []
        for s, seq in enumerate(seqs):
            n = len(seq.labels)
            if n == 1 and spec.moves:
                clips.append(_Clip(index, s, 0))
                continue
            clips += [
                _Clip(index, s, start)
                for start in range(0, n - self.clip_length + 1, self.clip_length)
            ]
        return clips

    def set_epoch(self, epoch: int) -> None:
        """Redraw the epoch's clips (mix, phases, per-clip seeds) from ``(seed, epoch)``."""
        self.epoch = int(epoch)
        rng = np.random.default_rng([self.seed, self.epoch, 7919])
        weights = np.array([s.weight for s in self.specs], dtype=np.float64)
        counts = np.floor(self.clips_per_epoch * weights / weights.sum()).astype(int)
        remainder = self.clips_per_epoch - int(counts.sum())
        for k in rng.choice(len(counts), size=remainder, replace=True, p=weights / weights.sum()):
            counts[k] += 1
        chosen: list[_Clip] = []
        for index, count in enumerate(counts):
            pool = self._phased_clips(index, rng)
            picks: list[_Clip] = []
            while len(picks) < count:
                order = rng.permutation(len(pool))
                picks += [pool[i] for i in order[: count - len(picks)]]
            chosen += picks
        if self.input_shape is not None:
            chosen = self._in_shape_batches(chosen, rng)
            order = np.arange(len(chosen))  # already shuffled, batch by batch
        else:
            order = rng.permutation(len(chosen))
        seeds = rng.integers(0, 2**63 - 1, size=len(chosen))
        self.items = [(chosen[i], int(seeds[j])) for j, i in enumerate(order)]

    def shape_of(self, clip: _Clip) -> tuple[int, int]:
        """The input ``(width, height)`` a clip runs at: its first frame's choice under the
        content rule, else the fixed canvas."""
        if self.input_shape is None:
            return self.input_width, self.input_height
        label = self.sequences[clip.spec][clip.sequence].labels[clip.start]
        return self.input_shape.choose(label.width, label.height)

    def _in_shape_batches(self, chosen: list[_Clip], rng: np.random.Generator) -> list[_Clip]:
        """``chosen`` regrouped into ``batch_size`` runs of one shape, the runs in random order,
        as many runs as ``len(chosen) // batch_size``: a shape's last, partial run is topped up
        with more of its own clips, and the runs beyond that count are left out at random."""
        size = self.batch_size
        groups: dict[tuple[int, int], list[_Clip]] = {}
        for index in rng.permutation(len(chosen)):
            groups.setdefault(self.shape_of(chosen[index]), []).append(chosen[index])
        runs: list[list[_Clip]] = []
        for shape in sorted(groups):
            group = groups[shape]
            short = (-len(group)) % size
            group = group + [group[int(i)] for i in rng.integers(0, len(group), size=short)]
            runs += [group[k : k + size] for k in range(0, len(group), size)]
        keep = sorted(rng.permutation(len(runs))[: len(chosen) // size].tolist())
        order = rng.permutation(len(keep))
        return [clip for k in order for clip in runs[keep[k]]]

    def _phased_clips(self, index: int, rng: np.random.Generator) -> list[_Clip]:
        """The spec's non-overlapping clips with a random phase per sequence (varies by epoch)."""
        out = []
        for s, seq in enumerate(self.sequences[index]):
            n = len(seq.labels)
            if n == 1 and self.specs[index].moves:
                out.append(_Clip(index, s, 0))
                continue
            if n < self.clip_length:
                continue
            phase = int(rng.integers(0, (n % self.clip_length) + 1))
            out += [
                _Clip(index, s, st)
                for st in range(phase, n - self.clip_length + 1, self.clip_length)
            ]
        return out or self.natural[index]

    def __len__(self) -> int:
        return len(self.items)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_cache"], state["_cached_bytes"] = {}, 0  # each worker fills its own
        return state

    def preload(self) -> int:
        """Decode every frame into the cache (up to its budget); returns how many are cached.

        Call before creating DataLoader workers: forked workers then share the decoded frames
        (copy-on-write) instead of each decoding its own, and keep them across epochs.
        """
        for seqs in self.sequences:
            for seq in seqs:
                for label in seq.labels:
                    if self._cached_bytes >= self.cache_bytes:
                        return len(self._cache)
                    self._load(seq.folder / label.image)
        return len(self._cache)

    def _load(self, path: Path) -> UInt8Image:
        image = self._cache.get(path)
        if image is None:
            image = load_rgb(path)
            if self._cached_bytes + image.nbytes <= self.cache_bytes:
                image.setflags(write=False)
                self._cache[path] = image
                self._cached_bytes += image.nbytes
        return image

    def __getitem__(self, i: int) -> dict[str, Any]:
        clip, seed = self.items[i]
        spec = self.specs[clip.spec]
        seq = self.sequences[clip.spec][clip.sequence]
        rng = np.random.default_rng(seed)
        s_len = self.clip_length
        if len(seq.labels) == 1:
            labels = [seq.labels[0]] * s_len
        else:
            labels = list(seq.labels[clip.start : clip.start + s_len])
        rotations: list[FloatArray | None] = [None] * s_len
        fill = "reflect"
        if spec.rotate:
            trajectory = rotation.sample_trajectory(rng, s_len, CLIP_TRAJECTORY)
            rotations = [rotation.camera_rotation(*row) for row in trajectory]
            fill = rotation.sample_fill(rng)
        elif spec.imu:
            rotations = list(self._replayed_motion(rng))
            fill = rotation.sample_fill(rng)
        width, height = self.shape_of(clip)
        aug = sample_augmentation(rng, width, height, self.augment_config) if self.augment else None
        frames = np.empty((s_len, height, width, 3), dtype=np.uint8)
        offsets = np.empty(s_len, dtype=np.float32)
        slopes = np.empty(s_len, dtype=np.float32)
        ups = np.empty((s_len, 3), dtype=np.float32)
        for t, label in enumerate(labels):
            image = self._load(seq.folder / label.image)
            if self.input_shape is None:
                fit = ImageFit.create(self.fit, image.shape[1], image.shape[0], width, height)
            else:
                fit = self.input_shape.fit_for_frame(
                    image.shape[1], image.shape[0], (width, height)
                )
            canvas, horizon, up = render_frame(
                image, label, fit, rotations[t], fill, aug, self.pad_value
            )
            frames[t] = canvas
            offsets[t], slopes[t] = horizon.offset, horizon.slope
            ups[t] = up
        return {
            "frames": torch.from_numpy(frames).permute(0, 3, 1, 2).contiguous(),
            "offset": torch.from_numpy(offsets),
            "slope": torch.from_numpy(slopes),
            "up": torch.from_numpy(ups),
            "source": labels[0].source + ("+rotate" if spec.rotate else "+imu" if spec.imu else ""),
            "sequence": seq.labels[0].sequence,
        }

    def _replayed_motion(self, rng: np.random.Generator) -> FloatArray:
        """``(S, 3, 3)``: a random window of a recorded motion after one random mount error."""
        motion = self.motions[int(rng.integers(len(self.motions)))]
        start = int(rng.integers(0, len(motion) - self.clip_length + 1))
        moves = rotation.motion_rotations(motion[start : start + self.clip_length])
        roll, pitch, yaw = (float(rng.uniform(-a, a)) for a in self.mount_deg)
        return moves @ rotation.camera_rotation(roll, pitch, yaw)


@dataclass(frozen=True)
class EvalSequence:
    """One whole sequence for evaluation.

    Attributes:
        name: the sequence name; folder: where its frames are.
        labels: the frames' labels in order (original image pixels).
        fits: per frame, how the original image maps into the input canvas; map a prediction back
            with ``fit.inverse(Horizon.from_normalized(offset, slope, W_in, H_in))``.
        pad_value: letterbox bar value.
    """

    name: str
    folder: Path
    labels: list[FrameLabel]
    fits: list[ImageFit]
    pad_value: int = 127

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def source(self) -> str:
        return self.labels[0].source

    def frame(self, index: int) -> UInt8Image:
        """The fitted RGB frame ``index`` as (3, H, W) uint8 (decoded now)."""
        image = load_rgb(self.folder / self.labels[index].image)
        return np.ascontiguousarray(
            apply_fit(image, self.fits[index], self.pad_value).transpose(2, 0, 1)
        )

    def iter_frames(self) -> Iterator[UInt8Image]:
        """Fitted frames (3, H, W) in order, decoded one at a time."""
        for index in range(len(self.labels)):
            yield self.frame(index)

    def frames(self, start: int = 0, stop: int | None = None) -> torch.Tensor:
        """Fitted frames ``start:stop`` as a uint8 tensor (S, 3, H, W)."""
        stop = len(self.labels) if stop is None else stop
        return torch.from_numpy(np.stack([self.frame(i) for i in range(start, stop)]))

    def targets(self) -> tuple[FloatArray, FloatArray]:
        """Normalised (offset, slope) of the truth in the input canvas, per frame."""
        lines = [
            fit.forward(label.horizon) for fit, label in zip(self.fits, self.labels, strict=True)
        ]
        return np.array([h.offset for h in lines]), np.array([h.slope for h in lines])

    def ups(self) -> FloatArray:
        """(S, 3) true unit up vectors (camera frame)."""
        return np.stack([_up(label) for label in self.labels])

    def intrinsics(self) -> list[Intrinsics]:
        return [label.intrinsics for label in self.labels]


def iter_eval_sequences(
    path: str | Path,
    input_width: int,
    input_height: int,
    fit: str = "letterbox",
    pad_value: int = 127,
    input_shape: InputShape | None = None,
) -> Iterator[EvalSequence]:
    """Yield every sequence under ``path`` whole, in order (``PATH[:weight]`` accepted, weight ignored).

    With ``input_shape`` (a content-shaped model's rule) a sequence runs as a service stream does:
    at the shape its first frame chooses, each frame of that size stretched to fill it, any other
    letterboxed into it (:meth:`~horizon.imaging.InputShape.fit_for_frame`); ``input_width``,
    ``input_height`` and ``fit`` are then unused.

    Raises:
        DatasetError: for a ``rotate:`` spec (materialise it first with ``horizon data rotate``).
    """
    spec = parse_spec(str(path)) if not Path(path).exists() else DataSpec(Path(path))
    if spec.rotate:
        raise DatasetError(
            f"{path}: evaluation needs fixed sequences; write them with 'horizon data rotate' first"
        )
    mode = _fit_mode(fit)
    for folder in find_sequences(spec.path):
        labels = read_labels(folder)
        if input_shape is not None:
            shape = input_shape.choose(labels[0].width, labels[0].height)
            fits = [input_shape.fit_for_frame(lab.width, lab.height, shape) for lab in labels]
        else:
            fits = [
                ImageFit.create(mode, label.width, label.height, input_width, input_height)
                for label in labels
            ]
        yield EvalSequence(labels[0].sequence, folder, labels, fits, pad_value)
