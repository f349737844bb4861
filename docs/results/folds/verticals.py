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

``--refine`` is a lead, not a method of the product. It takes ``horizon evaluate``'s
``per_frame.csv`` and, for each method named, turns each frame's line about the principal point
until the edges agree with its zenith. Then it prints the AUC before and after.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from horizon.data.labels import FrameLabel, find_sequences, read_labels
from horizon.geometry import Horizon, Intrinsics, Pose, horizon_from_up, up_from_horizon
from horizon.metrics import horizon_auc

WINDOW_DEG = 6.0
MIN_LENGTH = 15.0
MIN_SEGMENTS = 5


@dataclass(frozen=True)
class Segments:
    """Line segments of one image: ``(N, 2)`` endpoints ``a`` and ``b`` in pixels."""

    a: np.ndarray
    b: np.ndarray

    @property
    def lengths(self) -> np.ndarray:
        return np.hypot(*(self.b - self.a).T)


def find_segments(image: np.ndarray, min_length: float = MIN_LENGTH) -> Segments:
    """LSD segments of a BGR or grey image, those shorter than ``min_length`` pixels dropped."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    found = cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD).detect(grey)[0]
    ends = np.zeros((0, 4)) if found is None else found.reshape(-1, 4).astype(np.float64)
    segments = Segments(ends[:, :2], ends[:, 2:])
    keep = segments.lengths >= min_length
    return Segments(segments.a[keep], segments.b[keep])


def deviations(segments: Segments, up: npt.ArrayLike, k: npt.ArrayLike) -> np.ndarray:
    """Signed angle (radians, in [-pi/2, pi/2)) from the line joining each segment's midpoint and
    the vanishing point ``K up`` to the segment; positive where the segment leans more like a
    backslash (lower end to the right) than that line."""
    v = np.asarray(k, dtype=np.float64) @ np.asarray(up, dtype=np.float64)
    mid = 0.5 * (segments.a + segments.b)
    towards = v[:2][None, :] - mid * v[2]
    d = segments.b - segments.a
    # angle of a direction from the image's vertical, folded so a segment's two ends agree
    angle = np.arctan2(d[:, 0], d[:, 1]) - np.arctan2(towards[:, 0], towards[:, 1])
    return (angle + math.pi / 2) % math.pi - math.pi / 2


def weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    """The value below which half the total weight lies (the lower one at an exact tie)."""
    if len(values) == 0:
        raise ValueError("no values")
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, 0.5 * cumulative[-1])])


def residual_roll(
    segments: Segments,
    up: npt.ArrayLike,
    k: npt.ArrayLike,
    window_deg: float = WINDOW_DEG,
    min_segments: int = MIN_SEGMENTS,
) -> tuple[float, int] | None:
    """Length-weighted median deviation (degrees) of the near-vertical segments from the zenith of
    ``up`` and how many were kept, or None when fewer than ``min_segments`` are within the window."""
    dev = deviations(segments, up, k)
    keep = np.abs(dev) < math.radians(window_deg)
    if int(keep.sum()) < min_segments:
        return None
    return math.degrees(weighted_median(dev[keep], segments.lengths[keep])), int(keep.sum())


def _turn(up: np.ndarray, angle: float) -> np.ndarray:
    """``up`` turned by ``angle`` radians about the optical axis."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ up


def refine(
    horizon: Horizon,
    intrinsics: Intrinsics,
    segments: Segments,
    window_deg: float = WINDOW_DEG,
    min_segments: int = MIN_SEGMENTS,
    iterations: int = 3,
) -> Horizon:
    """``horizon`` turned about the optical axis until the image's near-verticals agree with its
    zenith; unchanged where fewer than ``min_segments`` segments are in the window."""
    up = up_from_horizon(horizon, intrinsics)
    k = intrinsics.matrix()
    for _ in range(iterations):
        found = residual_roll(segments, up, k, window_deg, min_segments)
        if found is None:
            break
        # turning up by +a about the optical axis turns its zenith's direction by -a
        up = _turn(up, -math.radians(found[0]))
    return horizon_from_up(up, intrinsics, horizon.width, horizon.height)


def agreement(folders: list[Path], window_deg: float, min_length: float) -> list[str]:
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
                segments = find_segments(image, min_length)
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


def refined_auc(path: Path, methods: list[str], window_deg: float, min_length: float) -> list[str]:
    """Markdown rows: per method of a ``per_frame.csv``, AUC before and after :func:`refine`."""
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
        segments = find_segments(image, min_length)
        k = Intrinsics.from_matrix(label.K)
        size = (label.width, label.height)
        truth = Horizon(*size, float(row["true_y_left"]), float(row["true_y_right"]))
        for method in methods:
            line = Horizon(*size, float(row[f"{method}_y_left"]), float(row[f"{method}_y_right"]))
            turned = refine(line, k, segments, window_deg)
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
    args = parser.parse_args(argv)
    if args.folders:
        print("\n".join(agreement(args.folders, args.window, args.min_length)), flush=True)
    if args.refine:
        if not args.methods:
            parser.error("--refine needs --methods")
        print("| set | method | AUC | AUC, turned by the edges |\n|---|---|---|---|")
        for path in args.refine:
            print(
                "\n".join(refined_auc(path, args.methods, args.window, args.min_length)), flush=True
            )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
