"""Do a still's verticals show its pitch too? A probe for single frames of an unseen rig (issue 30).

    python docs/results/folds/vertical_pitch.py --train-mean-from TRAIN... --data FOLDER [...]

World verticals converge at the zenith ``K up``. Rolling the camera turns them all alike (what
:func:`horizon.edges.refine` reads); pitching it turns each by about ``(x - cx) / f`` times the
pitch (keystone), so the spread of their lean across the image carries the pitch. For each labelled
frame (with its label's intrinsics) this finds the segments (:func:`horizon.edges.find_segments`,
the service's settings), keeps those within ``--window`` degrees of a start's zenith, and searches
roll and pitch within ``--span`` degrees of the start for the least length-weighted truncated
deviation
(``min(|dev|, --clip)``). It prints, per folder, the AUC of the start, of the start turned by the
edges (roll only, the service today) and of the fitted roll and pitch; and the fitted pitch's
error. Starts: the training mean's line (what a still of an unseen rig gets) and the truth moved by
+-1.5 degrees of pitch (can the fit find a known pitch back).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import cv2
import numpy as np

from horizon.baselines import TrainingMean
from horizon.data.labels import find_sequences, read_labels
from horizon.edges import Segments, deviations, find_segments, refine
from horizon.geometry import (
    Intrinsics,
    Pose,
    horizon_from_pose,
    max_horizon_error,
    pose_from_horizon,
)
from horizon.metrics import horizon_auc


def fit_pose(
    start: Pose, segments: Segments, k: np.ndarray, window: float, span: float, clip: float
) -> tuple[Pose, int]:
    """The roll and pitch within ``span`` of ``start`` whose zenith the start's near-verticals agree
    with best (coarse grid, then a finer one); the start itself with fewer than 5 of them."""
    if len(segments) < 5:
        return start, 0
    keep = np.abs(deviations(segments, start.up(), k)) < math.radians(window)
    if int(keep.sum()) < 5:
        return start, 0
    chosen = Segments(segments.a[keep], segments.b[keep])
    weights = chosen.lengths
    best = start
    for step, half in ((0.25, span), (0.05, 0.3)):
        offsets = np.arange(-half, half + 1e-9, step)
        centre, scores = best, []
        candidates = [
            Pose(centre.roll_deg + dr, centre.pitch_deg + dp) for dr in offsets for dp in offsets
        ]
        for pose in candidates:
            dev = np.abs(deviations(chosen, pose.up(), k))
            scores.append(float(np.sum(weights * np.minimum(dev, math.radians(clip)))))
        best = candidates[int(np.argmin(scores))]
    return best, int(keep.sum())


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train-mean-from", nargs="+", type=Path, required=True)
    parser.add_argument("--data", nargs="+", type=Path, required=True)
    parser.add_argument("--window", type=float, default=6.0)
    parser.add_argument("--span", type=float, default=3.0)
    parser.add_argument("--clip", type=float, default=2.0)
    args = parser.parse_args(argv)
    mean = TrainingMean.from_folders(args.train_mean_from)
    print(
        "| set | frames | fitted | training mean | + edges (roll) | + roll and pitch "
        "| pitch error, mean: median abs (deg) | truth -1.5 / +1.5: back within 0.5 deg |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for folder in args.data:
        errors: dict[str, list[float]] = {"mean": [], "edges": [], "fit": []}
        pitch_error, back, fitted, frames = [], [], 0, 0
        for sequence in find_sequences(folder):
            for label in read_labels(sequence):
                frames += 1
                image = cv2.imread(str(sequence / label.image))
                if image is None:
                    raise SystemExit(f"{sequence / label.image}: cannot read the image")
                segments = find_segments(image, bgr=True)
                k_obj = Intrinsics.from_matrix(label.K)
                k = k_obj.matrix()
                truth = label.horizon
                true_pose = pose_from_horizon(truth, k_obj)
                line = mean.predict(label.width, label.height)
                start = pose_from_horizon(line, k_obj)
                pose, used = fit_pose(start, segments, k, args.window, args.span, args.clip)
                fitted += used > 0
                size = (label.width, label.height)
                fit_line = horizon_from_pose(pose, k_obj, *size)
                turned = refine(line, k_obj, segments).horizon
                for name, estimate in (("mean", line), ("edges", turned), ("fit", fit_line)):
                    errors[name].append(max_horizon_error(estimate, truth))
                if used:
                    pitch_error.append(pose.pitch_deg - true_pose.pitch_deg)
                for shift in (-1.5, 1.5):
                    moved = Pose(true_pose.roll_deg, true_pose.pitch_deg + shift)
                    found, n = fit_pose(moved, segments, k, args.window, args.span, args.clip)
                    if n:
                        back.append(abs(found.pitch_deg - true_pose.pitch_deg) < 0.5)
        pe = np.asarray(pitch_error)
        auc = {name: 100 * horizon_auc(values) for name, values in errors.items()}
        print(
            f"| {folder} | {frames} | {fitted} | {auc['mean']:.2f} | {auc['edges']:.2f} "
            f"| {auc['fit']:.2f} | {pe.mean() if len(pe) else float('nan'):+.2f}: "
            f"{np.median(np.abs(pe)) if len(pe) else float('nan'):.2f} "
            f"| {np.mean(back) if back else float('nan'):.2f} of {len(back)} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
