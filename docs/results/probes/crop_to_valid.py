"""Probe (issue 15): does a model read the virtual re-mount off the border fill?

Writes a copy of a re-mounted dataset with every frame cropped to its ``valid`` box (the largest
axis-aligned box of real content, recorded by ``horizon data rotate``), so no fill (reflect, edge,
black, grey) is visible, and, as the control for the smaller field of view, the source frames
(the drive as recorded) cropped to the same boxes. Evaluate a model on the re-mounted set as
written, cropped, and on the control: a large drop from the first to the second that the control
does not show means the model used the fill's shape.

    python docs/results/probes/crop_to_valid.py --remounted data_cache/kitti0005_remount \
        --recorded data_cache/kitti/original/2011_09_26_drive_0005 --out runs/probe_borders
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import cv2

from horizon.data.crop import crop_label
from horizon.data.labels import (
    DatasetError,
    FrameLabel,
    find_sequences,
    read_labels,
    write_labels,
)


def valid_crop(valid: tuple[float, float, float, float]) -> tuple[int, int, int, int]:
    """``(x0, y0, w, h)``: whole pixels inside the ``valid`` box ``(x0, y0, x1, y1)``."""
    x0, y0 = math.ceil(valid[0]), math.ceil(valid[1])
    return x0, y0, math.floor(valid[2]) - x0, math.floor(valid[3]) - y0


def write_crop(
    folder: Path, label: FrameLabel, box: tuple[int, int, int, int], target: Path, name: str
) -> FrameLabel:
    """Write ``label``'s frame from ``folder`` cropped to ``box`` as ``target/name``."""
    image = cv2.imread(str(folder / label.image), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DatasetError(f"{folder / label.image}: missing or undecodable image")
    x0, y0, w, h = box
    if not cv2.imwrite(str(target / name), image[y0 : y0 + h, x0 : x0 + w]):
        raise DatasetError(f"{target / name}: cannot write image")
    return crop_label(label, box, name)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--remounted", type=Path, required=True)
    parser.add_argument("--recorded", type=Path, required=True, help="the source sequence")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    source = {label.image: label for label in read_labels(find_sequences(args.recorded)[0])}
    for folder in find_sequences(args.remounted):
        cropped, control = [], []
        for kind in ("cropped", "control"):
            (args.out / kind / folder.name).mkdir(parents=True, exist_ok=True)
        for label in read_labels(folder):
            if label.valid is None:
                raise DatasetError(f"{folder}: {label.image} has no valid box")
            box = valid_crop(label.valid)
            target = args.out / "cropped" / folder.name
            cropped.append(write_crop(folder, label, box, target, label.image))
            original = source[label.extra["source_image"]]
            target = args.out / "control" / folder.name
            control.append(write_crop(args.recorded, original, box, target, label.image))
        write_labels(args.out / "cropped" / folder.name, cropped)
        write_labels(args.out / "control" / folder.name, control)
        print(f"{folder.name}: {len(cropped)} frames")


if __name__ == "__main__":
    main()
