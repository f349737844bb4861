"""Do single frames show their pitch as vanishing points on the horizon? A probe (issue 30).

    python docs/results/folds/horizon_vp.py --train-mean-from TRAIN... --data FOLDER [...]

On a level road, world lines parallel to the ground (lane marks, kerbs, eaves, window rows) meet
at vanishing points on the horizon. Given the line's slope (the fold's training mean line turned by
the frame's verticals, :func:`horizon.edges.refine`: the roll a still gets today), this moves the
line up and down (``--span`` of the height) and scores each offset by the strongest point on it
that the frame's non-vertical segments point at: the length of the segments whose direction is
within ``--tolerance`` degrees of the direction from their midpoint to that point. The best offset
is the estimate. Prints, per folder, the AUC of the start and of the estimate, the estimate's
mean and median absolute offset error, and the same for the frames whose best point gathers at
least ``--min-support`` times the image width of segment length (a confidence).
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
from horizon.geometry import Horizon, Intrinsics, max_horizon_error, up_from_horizon
from horizon.metrics import horizon_auc


def offset_scores(
    line: Horizon,
    segments: Segments,
    shifts: np.ndarray,
    tolerance: float,
    up: np.ndarray,
    k: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Per shift (pixels, down positive): the best point's support (segment length) and its x."""
    w = line.width
    # not verticals (> 20 degrees from the zenith direction) and long enough
    far = np.abs(deviations(segments, up, k)) > math.radians(20.0)
    keep = far & (segments.lengths >= 20.0)
    a, b = segments.a[keep], segments.b[keep]
    lengths = np.hypot(*(b - a).T)
    mid = 0.5 * (a + b)
    d = (b - a) / lengths[:, None]
    xs = np.linspace(-0.5 * w, 1.5 * w, 401)
    support = np.zeros(len(shifts))
    best_x = np.zeros(len(shifts))
    if len(lengths) == 0:
        return support, best_x
    cos_tol = math.cos(math.radians(tolerance))
    for i, shift in enumerate(shifts):
        ys = line.y_left + (line.y_right - line.y_left) * xs / w + shift
        to = np.stack([xs[None, :] - mid[:, :1], ys[None, :] - mid[:, 1:2]], axis=-1)
        norm = np.linalg.norm(to, axis=-1)
        cos = np.abs(np.einsum("nj,npj->np", d, to)) / np.maximum(norm, 1e-9)
        # a segment on the line itself points at every point of it: it says nothing
        near = norm > 3.0 * lengths[:, None]
        score = ((cos > cos_tol) & near) * lengths[:, None]
        total = score.sum(axis=0)
        j = int(np.argmax(total))
        support[i], best_x[i] = total[j], xs[j]
    return support, best_x


def percent(errors: np.ndarray) -> float:
    """AUC in percent; NaN for no frames."""
    return 100 * horizon_auc(errors) if len(errors) else float("nan")


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train-mean-from", nargs="+", type=Path, required=True)
    parser.add_argument("--data", nargs="+", type=Path, required=True)
    parser.add_argument("--span", type=float, default=0.15)
    parser.add_argument("--tolerance", type=float, default=1.0)
    parser.add_argument("--min-support", type=float, default=1.0)
    args = parser.parse_args(argv)
    mean = TrainingMean.from_folders(args.train_mean_from)
    print(
        "| set | frames | start (mean + edges) | estimate | offset error, mean: median abs "
        "(x 10^-3) | confident frames | start there | estimate there |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for folder in args.data:
        start_err, est_err, conf, signed = [], [], [], []
        for sequence in find_sequences(folder):
            for label in read_labels(sequence):
                image = cv2.imread(str(sequence / label.image))
                if image is None:
                    raise SystemExit(f"{sequence / label.image}: cannot read the image")
                segments = find_segments(image, bgr=True)
                size = (label.width, label.height)
                k_obj = Intrinsics.default_for(*size)
                start = refine(mean.predict(*size), k_obj, segments).horizon
                up = up_from_horizon(start, k_obj)
                h = label.height
                shifts = np.arange(-args.span, args.span + 1e-9, 0.002) * h
                support, _ = offset_scores(
                    start, segments, shifts, args.tolerance, up, k_obj.matrix()
                )
                j = int(np.argmax(support))
                estimate = Horizon(
                    label.width, h, start.y_left + shifts[j], start.y_right + shifts[j]
                )
                truth = label.horizon
                start_err.append(max_horizon_error(start, truth))
                est_err.append(max_horizon_error(estimate, truth))
                mid = 0.5 * (estimate.y_left + estimate.y_right - truth.y_left - truth.y_right)
                signed.append(mid / h)
                conf.append(support[j] >= args.min_support * label.width)
        s, e, c, m = map(np.asarray, (start_err, est_err, conf, signed))
        print(
            f"| {folder} | {len(s)} | {percent(s):.2f} | {percent(e):.2f} "
            f"| {1000 * m.mean():+.0f}: {1000 * np.median(np.abs(m)):.0f} | {int(c.sum())} "
            f"| {percent(s[c]):.2f} | {percent(e[c]):.2f} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
