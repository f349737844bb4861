"""Probe: what a frame without a focus of expansion should feed the mount estimator (session 21).

For each evaluated sequence (a ``horizon evaluate`` run's ``per_frame.csv``: its raw ``model``
lines), every frame's line is turned by its edges and moved through its epipole by
``horizon.evaluation.edge_turned`` and ``motion_moved``, as ``horizon evaluate`` does; then
epipoles are removed at random from a share ``p`` of the frames (3 seeds each), and the mount
estimator (``horizon.calibration.calibrate_sequence``, the service's defaults) runs on two feeds:
such a frame's edge-turned line **unmoved** (what the service does), or moved by the last
epipole's **shift** (the same vertical move in pixels).

Measured on the served default's validation sets (drive 0013, sequence 04, their re-mounts): at
p = 0.5 the unmoved feed lost 2.7-4.9 points and the shift 0.7-1.1, so the shift looked right.
**Not adopted**: tried in the service's own path (``service_check.py``), it changed the
validation sets by -0.02 to +0.01 (they miss an epipole on 1-2 % of their frames) and the
report-only drive 0005 by -4.56 as recorded (89.89 -> 85.33), -5.49 re-mounted (82.74 -> 77.25)
and +5.16 on its 16:9 crop (81.78 -> 86.94), where 14-50 % of the frames have none. Real gaps are
not random ones: the last epipole before a gap is often a poor one, and the shift repeats it. The
probe stays as the record; random removal is not a validation of what to do in a real gap.

Usage: python docs/results/probes/motion_dropout.py RUN/per_frame.csv... (e.g. the runs of
``docs/results/fast/evaluate_fast.sh`` under ``runs/fast/eval/default/``)
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import numpy as np

from horizon.calibration import calibrate_sequence
from horizon.data.labels import read_labels
from horizon.evaluation import EvalSequence, MethodResult, edge_turned, motion_moved
from horizon.geometry import Horizon, Intrinsics
from horizon.metrics import horizon_auc

SHARES = (0.0, 0.1, 0.3, 0.5, 0.8)
SEEDS = 3
# raw, edge-turned, through its epipole (None: none), the labelled y at the two borders
Frame = tuple[Horizon, Horizon, Horizon | None, float, float]


def frames(per_frame: Path) -> dict[str, list[Frame]]:
    """Per sequence: each frame's raw and turned lines, its line through its epipole (None: none)
    and the labelled border heights; the lines from evaluate's own ``edge_turned`` and
    ``motion_moved``."""
    rows: dict[str, list[dict[str, str]]] = defaultdict(list)
    with per_frame.open() as f:
        for row in csv.DictReader(f):
            rows[row["sequence"]].append(row)
    sequences, raw = [], MethodResult()
    for name, sequence in rows.items():
        folder = Path(name.split("@", 1)[1])
        labels = read_labels(folder)
        picked = [labels[int(row["frame"])] for row in sequence]
        sequences.append(EvalSequence(name, folder, picked))
        raw.horizons[name] = [
            Horizon(lab.width, lab.height, float(row["model_y_left"]), float(row["model_y_right"]))
            for lab, row in zip(picked, sequence, strict=True)
        ]
    turned = edge_turned(raw, sequences)
    moved, _ = motion_moved(turned, sequences)
    out: dict[str, list[Frame]] = {}
    for name, sequence in rows.items():
        out[name] = [
            # motion_moved keeps a frame's line itself where it found no epipole
            (r, t, None if m is t else m, float(row["true_y_left"]), float(row["true_y_right"]))
            for r, t, m, row in zip(
                raw.horizons[name],
                turned.horizons[name],
                moved.horizons[name],
                sequence,
                strict=True,
            )
        ]
    return out


def auc(data: dict[str, list[Frame]], share: float, carry: bool, seed: int) -> float:
    rng = np.random.default_rng(seed)
    errors = []
    for items in data.values():
        fed: list[Horizon] = []
        shift = None
        for _raw, turned, moved, _tl, _tr in items:
            if moved is not None and rng.random() >= share:
                fed.append(moved)
                shift = moved.y_left - turned.y_left
            elif carry and shift is not None:
                fed.append(
                    Horizon(
                        turned.width, turned.height, turned.y_left + shift, turned.y_right + shift
                    )
                )
            else:
                fed.append(turned)
        first = items[0][0]
        lines, _ = calibrate_sequence(fed, Intrinsics.default_for(first.width, first.height))
        for line, (raw, _t, _m, tl, tr) in zip(lines, items, strict=True):
            errors.append(max(abs(line.y_left - tl), abs(line.y_right - tr)) / raw.height)
    return 100.0 * horizon_auc(errors)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("per_frame", nargs="+", type=Path)
    args = parser.parse_args()
    print("| set | " + " | ".join(f"p={p} unmoved / shift" for p in SHARES) + " |")
    print("|---" * (len(SHARES) + 1) + "|")
    for path in args.per_frame:
        data = frames(path)
        cells = []
        for share in SHARES:
            seeds = range(1 if share == 0 else SEEDS)
            unmoved = np.mean([auc(data, share, False, s) for s in seeds])
            kept = np.mean([auc(data, share, True, s) for s in seeds])
            cells.append(f"{unmoved:.2f} / {kept:.2f}")
        print(f"| {path.parent.name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
