"""Fit and measure the stream's mount estimator (horizon.calibration) on the served default's lines.

Reads the per-frame lines of the served default (``models/default.onnx``) that ``horizon evaluate``
wrote into ``docs/results/<set>/per_frame.csv`` (the paper format, 625x190; poses with the service's
default intrinsics ``Intrinsics.default_for(625, 190)``, as a stream without intrinsics gets them), so
it needs neither the model nor the data. Three parts:

1. **noise**: the network's per-frame roll and pitch error around its per-sequence mean on the
   validation drives 0013 and 04 as recorded (the measurement noise of the filter);
2. **choice**: the mount's time constant over a grid, scored on the validation sets only (0013, 04
   and their re-mounts: mean calibrated AUC);
3. **report**: raw, smoothed and calibrated AUC, A_TV and border bias on every set, the frames until
   the mount sd is under 0.5 deg, and drive 0005 frames 0-49 (report-only, never used to choose).

Usage: python docs/results/calibration/fit.py [--results docs/results] [--json out.json]
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from dataclasses import replace
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np

from horizon.calibration import CalibrationParams, calibrate_sequence, frames_to_settle, measure
from horizon.geometry import Horizon, Intrinsics, max_horizon_error
from horizon.metrics import average_total_variation, horizon_auc

WIDTH, HEIGHT = 625, 190
VALIDATION = ("kitti0013", "odometry04", "kitti0013_remount8", "odometry04_remount12")
REPORT_ONLY = ("kitti0005",)
AS_RECORDED = ("kitti0013", "odometry04")
MOUNT_TAUS = (50.0, 100.0, 200.0)
NOISE_TAUS = (0.3, 2.0, 6.5)  # 0.3: the network's error as white noise; 6.5: its fitted AR(1)


def read_set(path: Path) -> dict[str, dict[str, list[Horizon]]]:
    """Per sequence: ``truth``, ``model`` and ``smoothed`` lines in 625x190 pixels."""
    out: dict[str, dict[str, list[Horizon]]] = defaultdict(lambda: defaultdict(list))
    with path.open() as fh:
        for row in csv.DictReader(fh):
            seq = out[row["sequence"]]
            for key, prefix in (
                ("truth", "true"),
                ("model", "model"),
                ("smoothed", "model_smoothed"),
            ):
                seq[key].append(
                    Horizon(
                        WIDTH,
                        HEIGHT,
                        float(row[f"{prefix}_y_left"]),
                        float(row[f"{prefix}_y_right"]),
                    )
                )
    return out


def noise_fit(sets: dict[str, Any], k: Intrinsics) -> dict[str, float]:
    """The network's per-frame pose error sd around its per-sequence mean (degrees)."""
    residuals: list[np.ndarray] = []
    for name in AS_RECORDED:
        for seq in sets[name].values():
            err = np.array(
                [
                    [a.roll_deg - b.roll_deg, a.pitch_deg - b.pitch_deg]
                    for a, b in (
                        (measure(m, k), measure(t, k))
                        for m, t in zip(seq["model"], seq["truth"], strict=True)
                    )
                ]
            )
            residuals.append(err - err.mean(axis=0))
    stacked = np.concatenate(residuals)
    sd = stacked.std(axis=0, ddof=len(residuals) / len(stacked))
    return {"noise_roll_sd_deg": float(sd[0]), "noise_pitch_sd_deg": float(sd[1])}


def noise_tau(sets: dict[str, Any], k: Intrinsics) -> dict[str, float]:
    """AR(1) time constant (frames) of the network's error on the validation drives as recorded."""
    num, den = np.zeros(2), np.zeros(2)
    for name in AS_RECORDED:
        for seq in sets[name].values():
            err = np.array(
                [
                    [a.roll_deg - b.roll_deg, a.pitch_deg - b.pitch_deg]
                    for a, b in (
                        (measure(m, k), measure(t, k))
                        for m, t in zip(seq["model"], seq["truth"], strict=True)
                    )
                ]
            )
            err -= err.mean(axis=0)
            num += (err[1:] * err[:-1]).sum(axis=0)
            den += (err**2).sum(axis=0)
    rho = num / den
    return {"roll": float(-1 / np.log(rho[0])), "pitch": float(-1 / np.log(rho[1]))}


def scores(sets: dict[str, Any], name: str, params: CalibrationParams, k: Intrinsics) -> dict:
    """Raw, smoothed and calibrated AUC, A_TV and bias of one set; frames to settle per sequence."""
    errors: dict[str, list[list[float]]] = defaultdict(list)
    bias: dict[str, list[float]] = defaultdict(list)
    settle = []
    for seq in sets[name].values():
        calibrated, poses = calibrate_sequence(seq["model"], k, params)
        settle.append(frames_to_settle(poses))
        for method, lines in (
            ("raw", seq["model"]),
            ("smoothed", seq["smoothed"]),
            ("calibrated", calibrated),
        ):
            errors[method].append(
                [max_horizon_error(h, t) for h, t in zip(lines, seq["truth"], strict=True)]
            )
            bias[method] += [
                0.5 * ((h.y_left - t.y_left) + (h.y_right - t.y_right))
                for h, t in zip(lines, seq["truth"], strict=True)
            ]
    return {
        method: {
            "auc": 100 * horizon_auc([e for s in seqs for e in s]),
            "atv": 1000 * average_total_variation(seqs),
            "bias_px": float(np.mean(bias[method])),
        }
        for method, seqs in errors.items()
    } | {"settle_frames": settle}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("docs/results"))
    parser.add_argument("--json", type=Path, help="also write the numbers here")
    args = parser.parse_args()
    k = Intrinsics.default_for(WIDTH, HEIGHT)
    sets = {n: read_set(args.results / n / "per_frame.csv") for n in VALIDATION + REPORT_ONLY}
    noise = noise_fit(sets, k)
    print("noise (validation drives as recorded):", {a: round(b, 3) for a, b in noise.items()})
    base = replace(CalibrationParams(), **{a: round(b, 2) for a, b in noise.items()})
    print("noise time constant (lag-1 autocorrelation):", noise_tau(sets, k))
    choice = {}
    for tau, noise_tau_frames, blend in product(MOUNT_TAUS, NOISE_TAUS, (False, True)):
        params = replace(
            base,
            time_constant_frames=tau,
            noise_roll_tau_frames=noise_tau_frames,
            noise_pitch_tau_frames=noise_tau_frames,
            blend_until_calibrated=blend,
        )
        aucs = [scores(sets, n, params, k)["calibrated"]["auc"] for n in VALIDATION]
        choice[f"{tau:g}/{noise_tau_frames:g}/{blend}"] = (float(np.mean(aucs)), params)
        print(
            f"mount tau {tau:g}, noise tau {noise_tau_frames:g}, blend {blend}: calibrated AUC "
            + " ".join(f"{a:.2f}" for a in aucs)
            + f", mean {np.mean(aucs):.2f}"
        )
    best = max(choice, key=lambda key: choice[key][0])
    params = choice[best][1]
    print(f"chosen (mount tau / noise tau / blend): {best}")
    report = {}
    for name in VALIDATION + REPORT_ONLY:
        report[name] = scores(sets, name, params, k)
        row = report[name]
        cells = "  ".join(
            f"{m} {row[m]['auc']:.2f}/{row[m]['atv']:.2f}/{row[m]['bias_px']:+.2f}"
            for m in ("raw", "smoothed", "calibrated")
        )
        settled = [f for f in row["settle_frames"] if f is not None]
        span = f"{min(settled)}-{max(settled)}" if settled else "never"
        print(f"{name:22s} AUC/A_TV/bias px: {cells}  settle {span} frames")
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "noise": noise,
                    "choice": {key: value[0] for key, value in choice.items()},
                    "chosen": best,
                    "report": report,
                },
                indent=1,
            )
        )


if __name__ == "__main__":
    main()
