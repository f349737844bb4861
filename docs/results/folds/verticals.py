"""Do the images show the labelled roll? Near-vertical edges against the labels' zenith (issue 30).

    python docs/results/folds/verticals.py FOLDER [FOLDER...]
    python docs/results/folds/verticals.py --refine PER_FRAME.CSV [...] --methods NAME [NAME...]

The fold runs read the 2011_09_30 camera about 1.7 deg too level. Either the networks miss a
roll that the images show, or the OXTS labels of that rig carry a roll that no image could show
(an IMU-to-camera calibration error). The images can say which. World verticals (poles,
building edges) project to lines through the zenith vanishing point ``v = K up``. For every
labelled frame under each FOLDER, this finds line segments (OpenCV's LSD) and measures the signed
angle between each segment and the line from its midpoint to the labelled zenith. It keeps those
within ``--window`` degrees and at least ``--min-length`` pixels long, and takes their
length-weighted median. It prints, per sequence, the mean of those medians beside the labelled
roll. A mean near 0 says the label's roll is the one the images show.

The measurement is :mod:`horizon.edges`'s. ``--refine`` takes ``horizon evaluate``'s
``per_frame.csv`` and, for each method named, turns each frame's line about the principal point
until the edges agree with its zenith (:func:`horizon.edges.refine`), and prints the
AUC before and after.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np

from horizon.data.labels import FrameLabel, find_sequences, read_labels
from horizon.edges import MIN_LENGTH, WINDOW_DEG, Segments, find_segments, refine, residual_roll
from horizon.geometry import Horizon, Intrinsics, Pose
from horizon.metrics import horizon_auc


def segments_of(image: np.ndarray, min_length: float, lsd_scale: float) -> Segments:
    return find_segments(image, min_length, lsd_scale=lsd_scale)


def agreement(
    folders: list[Path], window_deg: float, min_length: float, lsd_scale: float = 0.8
) -> list[str]:
    """Markdown rows: per sequence, the frames with enough edges, the mean and sd of their residual
    roll against the labels, the same against a level camera, and the labelled roll."""
    rows = [
        "| sequence | frames (with edges) | edges vs labels (deg) | sd | edges vs level (deg) "
        "| labelled roll (deg) |",
        "|---|---|---|---|---|---|",
    ]
    for folder in folders:
        for sequence in find_sequences(folder):
            to_label, to_level, rolls, total = [], [], [], 0
            for label in read_labels(sequence):
                total += 1
                image = cv2.imread(str(sequence / label.image))
                if image is None:
                    raise SystemExit(f"{sequence / label.image}: cannot read the image")
                segments = segments_of(image, min_length, lsd_scale)
                found = residual_roll(segments, label.gravity, label.K, window_deg)
                level = residual_roll(segments, (0.0, 1.0, 0.0), label.K, window_deg + 6.0)
                if found is None or level is None:
                    continue
                to_label.append(found[0])
                to_level.append(level[0])
                rolls.append(Pose.from_up(-np.asarray(label.gravity)).roll_deg)
            if not to_label:
                rows.append(f"| {sequence.name} | 0 of {total} | — | — | — | — |")
                continue
            rows.append(
                f"| {sequence.name} | {len(to_label)} of {total} | {np.mean(to_label):+.2f} "
                f"| {np.std(to_label):.2f} | {np.mean(to_level):+.2f} | {np.mean(rolls):+.2f} |"
            )
    return rows


def refined_auc(
    path: Path,
    methods: list[str],
    window_deg: float,
    min_length: float,
    lsd_scale: float = 0.8,
    default_intrinsics: bool = False,
) -> list[str]:
    """Markdown rows: per method of a ``per_frame.csv``, AUC before and after :func:`refine` (with
    the label's intrinsics, or the service's default ones for the image's size)."""
    errors: dict[str, list[float]] = defaultdict(list)
    labels: dict[str, dict[int, FrameLabel]] = {}
    with path.open(newline="") as handle:
        frames = list(csv.DictReader(handle))
    for row in frames:
        folder = row["sequence"].split("@", 1)[1]
        if folder not in labels:
            labels[folder] = {label.frame: label for label in read_labels(folder)}
        label = labels[folder][int(row["frame"])]
        image = cv2.imread(str(Path(folder) / label.image))
        segments = segments_of(image, min_length, lsd_scale)
        size = (label.width, label.height)
        k = Intrinsics.default_for(*size) if default_intrinsics else Intrinsics.from_matrix(label.K)
        truth = Horizon(*size, float(row["true_y_left"]), float(row["true_y_right"]))
        for method in methods:
            line = Horizon(*size, float(row[f"{method}_y_left"]), float(row[f"{method}_y_right"]))
            turned = refine(line, k, segments, window_deg).horizon
            for name, estimate in ((method, line), (f"{method} + edges", turned)):
                errors[name].append(
                    max(abs(estimate.y_left - truth.y_left), abs(estimate.y_right - truth.y_right))
                    / truth.height
                )
    return [
        f"| {path.parent.name} | {m} | {100 * horizon_auc(errors[m]):.2f} "
        f"| {100 * horizon_auc(errors[f'{m} + edges']):.2f} |"
        for m in methods
    ]


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="*", type=Path)
    parser.add_argument("--refine", nargs="*", type=Path, default=[])
    parser.add_argument("--methods", nargs="*", default=[])
    parser.add_argument("--window", type=float, default=WINDOW_DEG)
    parser.add_argument("--min-length", type=float, default=MIN_LENGTH)
    parser.add_argument(
        "--lsd-scale",
        type=float,
        default=0.8,
        help="LSD's down-sampling (0.8, OpenCV's default, gave the folds README's numbers; the "
        "service uses horizon.edges.LSD_SCALE)",
    )
    parser.add_argument(
        "--default-intrinsics",
        action="store_true",
        help="turn lines with the service's default intrinsics (60 degrees wide, centred), as a "
        "client that sends none gets, instead of the label's",
    )
    args = parser.parse_args(argv)
    if args.folders:
        print(
            "\n".join(agreement(args.folders, args.window, args.min_length, args.lsd_scale)),
            flush=True,
        )
    if args.refine:
        if not args.methods:
            parser.error("--refine needs --methods")
        print("| set | method | AUC | AUC, turned by the edges |\n|---|---|---|---|")
        for path in args.refine:
            print(
                "\n".join(
                    refined_auc(
                        path,
                        args.methods,
                        args.window,
                        args.min_length,
                        args.lsd_scale,
                        args.default_intrinsics,
                    )
                ),
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
