"""``horizon data crop``: a dataset seen through a camera of another aspect ratio (e.g. 16:9).

A centred crop is the same camera with a smaller sensor: the horizon moves exactly
(:meth:`horizon.geometry.Horizon.crop`), the principal point shifts by the crop's corner, gravity is
unchanged. Used to show real KITTI frames (3.3:1) as a 16:9 dashcam would see them.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from horizon.data.labels import (
    DatasetError,
    FrameLabel,
    building_dataset,
    find_sequences,
    read_labels,
    write_labels,
)
from horizon.geometry import Intrinsics


def parse_aspect(text: str) -> float:
    """``"16:9"`` (or ``"1.778"``) as width / height."""
    try:
        if ":" in text:
            w, h = (float(v) for v in text.split(":", 1))
            value = w / h
        else:
            value = float(text)
    except (ValueError, ZeroDivisionError) as exc:
        raise DatasetError(f"aspect {text!r}: expected W:H such as 16:9") from exc
    if not value > 0:
        raise DatasetError(f"aspect {text!r} must be positive")
    return value


def centre_crop(width: int, height: int, aspect: float) -> tuple[int, int, int, int]:
    """``(x0, y0, w, h)`` of the largest centred crop with ``w / h`` closest to ``aspect``."""
    if width / height > aspect:
        w = max(1, min(width, int(round(height * aspect))))
        return (width - w) // 2, 0, w, height
    h = max(1, min(height, int(round(width / aspect))))
    return 0, (height - h) // 2, width, h


def crop_label(label: FrameLabel, box: tuple[int, int, int, int], image: str) -> FrameLabel:
    """The label of the crop ``box = (x0, y0, w, h)`` of ``label``'s frame."""
    x0, y0, w, h = box
    horizon = label.horizon.crop(x0, y0, w, h)
    k = label.intrinsics
    valid = None
    if label.valid is not None:
        a, b, c, d = label.valid
        valid = (max(a - x0, 0.0), max(b - y0, 0.0), min(c - x0, float(w)), min(d - y0, float(h)))
    cropped = FrameLabel.from_geometry(
        image,
        horizon,
        Intrinsics(k.fx, k.fy, k.cx - x0, k.cy - y0),
        label.gravity,
        label.sequence,
        label.frame,
        label.source,
        timestamp=label.timestamp,
        valid=valid,
        extra={**label.extra, "crop": [x0, y0, w, h]},
    )
    return replace(cropped, gravity=label.gravity)


def build_cropped(
    src: Path, out: Path, aspect: float, log: Callable[[str], None] = print
) -> dict[str, int]:
    """Write every sequence of ``src`` centre-cropped to ``aspect`` into ``out`` (atomically)."""
    sequences = find_sequences(src)
    written: dict[str, int] = {}
    with building_dataset(out) as tmp:
        for folder in sequences:
            labels = read_labels(folder)
            target = tmp / folder.name
            target.mkdir()
            new_labels = []
            for label in labels:
                image = cv2.imread(str(folder / label.image), cv2.IMREAD_UNCHANGED)
                if image is None:
                    raise DatasetError(f"{folder / label.image}: missing or undecodable image")
                box = centre_crop(label.width, label.height, aspect)
                x0, y0, w, h = box
                crop = np.ascontiguousarray(image[y0 : y0 + h, x0 : x0 + w])
                (target / label.image).parent.mkdir(parents=True, exist_ok=True)
                jpeg = Path(label.image).suffix.lower() in (".jpg", ".jpeg")
                params = [cv2.IMWRITE_JPEG_QUALITY, 95] if jpeg else []
                if not cv2.imwrite(str(target / label.image), crop, params):
                    raise DatasetError(f"{target / label.image}: cannot write image")
                new_labels.append(crop_label(label, box, label.image))
            write_labels(target, new_labels)
            written[folder.name] = len(new_labels)
    log(f"wrote {len(written)} sequence(s), {sum(written.values())} frames, cropped to {out}")
    return written


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--src", type=Path, required=True, help="label-format dataset")
    parser.add_argument("--out", type=Path, required=True, help="output dataset folder")
    parser.add_argument("--aspect", default="16:9", help="target aspect W:H (default 16:9)")


def run(args: argparse.Namespace) -> int:
    build_cropped(args.src, args.out, parse_aspect(args.aspect))
    return 0
