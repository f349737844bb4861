"""The one label format every data source writes and every consumer reads.

A dataset is a folder of sequence folders; each sequence folder holds its frames and a
``labels.jsonl`` with one JSON object per frame, in frame order. Coordinates follow
:mod:`horizon.geometry` (x right, y down, origin at the image's top-left corner; camera frame x right,
y down, z forward).

Required fields per frame:
    image: path of the frame, relative to the sequence folder.
    width, height: the frame's size in pixels.
    left: ``[0, y]`` and right: ``[width, y]``: the horizon's border points in this frame's pixels.
    K: 3x3 intrinsics for this frame (row-major nested lists).
    gravity: unit gravity vector (pointing down) in camera coordinates.
    sequence: the sequence's name; frame: the frame index within the sequence; source: e.g. ``kitti``.
Optional fields: ``timestamp`` (seconds), ``valid`` (``[x0, y0, x1, y1]``: the part of the frame that
holds real image content, e.g. inside rotation borders), and source-specific extras under ``extra``.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from horizon.geometry import Horizon, Intrinsics

LABELS_FILE = "labels.jsonl"


class DatasetError(ValueError):
    """A dataset file is missing, malformed or inconsistent; the message names the file."""


@dataclass(frozen=True)
class FrameLabel:
    """One frame's ground truth (see the module docstring for the fields)."""

    image: str
    width: int
    height: int
    y_left: float
    y_right: float
    K: tuple[tuple[float, float, float], ...]
    gravity: tuple[float, float, float]
    sequence: str
    frame: int
    source: str
    timestamp: float | None = None
    valid: tuple[float, float, float, float] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def horizon(self) -> Horizon:
        return Horizon(self.width, self.height, self.y_left, self.y_right)

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics.from_matrix(self.K)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "image": self.image,
            "width": self.width,
            "height": self.height,
            "left": [0, self.y_left],
            "right": [self.width, self.y_right],
            "K": [list(row) for row in self.K],
            "gravity": list(self.gravity),
            "sequence": self.sequence,
            "frame": self.frame,
            "source": self.source,
        }
        if self.timestamp is not None:
            out["timestamp"] = self.timestamp
        if self.valid is not None:
            out["valid"] = list(self.valid)
        if self.extra:
            out["extra"] = self.extra
        return out

    @classmethod
    def from_json(cls, obj: dict[str, Any], where: str = "<label>") -> FrameLabel:
        try:
            k = np.asarray(obj["K"], dtype=np.float64).reshape(3, 3)
            g = np.asarray(obj["gravity"], dtype=np.float64).reshape(3)
            return cls(
                image=str(obj["image"]),
                width=int(obj["width"]),
                height=int(obj["height"]),
                y_left=float(obj["left"][1]),
                y_right=float(obj["right"][1]),
                K=_matrix_tuple(k),
                gravity=(float(g[0]), float(g[1]), float(g[2])),
                sequence=str(obj["sequence"]),
                frame=int(obj["frame"]),
                source=str(obj["source"]),
                timestamp=None if obj.get("timestamp") is None else float(obj["timestamp"]),
                valid=None if obj.get("valid") is None else tuple(float(v) for v in obj["valid"]),  # type: ignore[arg-type]
                extra=dict(obj.get("extra") or {}),
            )
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise DatasetError(f"{where}: malformed label ({type(exc).__name__}: {exc})") from exc

    @classmethod
    def from_geometry(
        cls,
        image: str,
        horizon: Horizon,
        intrinsics: Intrinsics,
        gravity: Iterable[float],
        sequence: str,
        frame: int,
        source: str,
        **kwargs: Any,
    ) -> FrameLabel:
        k = intrinsics.matrix()
        g = np.asarray(list(gravity), dtype=np.float64)
        g = g / np.linalg.norm(g)
        return cls(
            image=image,
            width=int(round(horizon.width)),
            height=int(round(horizon.height)),
            y_left=horizon.y_left,
            y_right=horizon.y_right,
            K=_matrix_tuple(k),
            gravity=(float(g[0]), float(g[1]), float(g[2])),
            sequence=sequence,
            frame=frame,
            source=source,
            **kwargs,
        )


def _matrix_tuple(k: np.ndarray) -> tuple[tuple[float, float, float], ...]:
    return tuple((float(row[0]), float(row[1]), float(row[2])) for row in k)


def read_labels(sequence_dir: str | os.PathLike[str]) -> list[FrameLabel]:
    """Read a sequence folder's ``labels.jsonl`` (frames in file order)."""
    path = Path(sequence_dir) / LABELS_FILE
    if not path.is_file():
        raise DatasetError(f"{path}: no labels file")
    return read_labels_file(path)


def read_labels_file(path: str | os.PathLike[str]) -> list[FrameLabel]:
    """Read one labels file (JSON lines, any name), frames in file order."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such labels file")
    labels = []
    with path.open() as fh:
        for number, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as exc:
                raise DatasetError(f"{path}:{number}: not JSON ({exc})") from exc
            labels.append(FrameLabel.from_json(obj, f"{path}:{number}"))
    if not labels:
        raise DatasetError(f"{path}: no frames")
    return labels


def write_labels(sequence_dir: str | os.PathLike[str], labels: Iterable[FrameLabel]) -> Path:
    """Write ``labels.jsonl`` atomically (temporary file, then rename)."""
    folder = Path(sequence_dir)
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".labels.", suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        for label in labels:
            fh.write(json.dumps(label.to_json()) + "\n")
    target = folder / LABELS_FILE
    os.replace(tmp, target)
    return target


def find_sequences(root: str | os.PathLike[str]) -> list[Path]:
    """Sequence folders under ``root`` (``root`` itself if it is one), sorted by path."""
    base = Path(root)
    if (base / LABELS_FILE).is_file():
        return [base]
    found = sorted(p.parent for p in base.rglob(LABELS_FILE))
    if not found:
        raise DatasetError(f"{base}: no sequence folders (no {LABELS_FILE} below it)")
    return found


def iter_dataset(root: str | os.PathLike[str]) -> Iterator[tuple[Path, list[FrameLabel]]]:
    """Yield ``(sequence_dir, labels)`` for every sequence under ``root``."""
    for folder in find_sequences(root):
        yield folder, read_labels(folder)


def publish_dataset(built: str | os.PathLike[str], target: str | os.PathLike[str]) -> Path:
    """Move a fully written dataset folder ``built`` to ``target``, replacing any old one.

    Two renames (old out of the way, new in) keep the window in which ``target`` is missing to a
    moment; the old folder is deleted afterwards. ``built`` must be on the same file system.
    """
    new, out = Path(built), Path(target)
    old = None
    if out.exists():
        old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old"))
        os.replace(out, old / out.name)
    os.replace(new, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return out


@contextlib.contextmanager
def building_dataset(target: str | os.PathLike[str]) -> Iterator[Path]:
    """A fresh folder beside ``target`` to write a whole dataset into.

    When the block ends normally the folder replaces ``target`` (:func:`publish_dataset`); when
    anything is raised (including ``KeyboardInterrupt``) it is deleted and ``target`` is left as it
    was, so a reader never sees a half-written dataset.
    """
    out = Path(target)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.tmp"))
    try:
        yield tmp
        publish_dataset(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
