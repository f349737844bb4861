"""Fit and measure the stream's mount estimator (horizon.calibration) on the served default's lines.

Reads the per-frame lines of the served default (``models/default.onnx``) that ``horizon evaluate``
wrote into ``docs/results/<set>/per_frame.csv`` (the paper format, 625x190, or the 16:9 crop,
667x375; poses with the service's default intrinsics ``Intrinsics.default_for(W, H)``, as a stream
without intrinsics gets them), so it needs neither the model nor the data. Three parts:

1. **noise**: the network's per-frame roll and pitch error around its per-sequence mean on the
   validation drives 0013 and 04 as recorded (the measurement noise of the filter), and its lag-1
   autocorrelation;
2. **choice**: the mount's time constant, the network error's time constant, the warm-up (the
   network's first frames after a start count as noisier) and the blend over a grid, scored on the validation sets only (0013, 04 and their four re-mounted sets: mean
   calibrated AUC);
3. **report**: raw, smoothed and calibrated AUC, A_TV and border bias on every set, the frames until
   the mount sd is under 0.5 deg, and the sets of drive 0005 (report-only, never used to choose;
   the grid's readings on drive 0005 frames 0-49 are printed after the choice, for the record).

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

WIDTHS = {190: 625, 375: 667}  # the paper format and the 16:9 crop, by height
VALIDATION = (
    "kitti0013",
    "odometry04",
    "kitti0013_remount",
    "kitti0013_remount8",
    "odometry04_remount",
    "odometry04_remount12",
)
REPORT_ONLY = ("kitti0005", "kitti0005_remount", "kitti0005_16x9", "kitti0005_remount_16x9")
AS_RECORDED = ("kitti0013", "odometry04")
MOUNT_TAUS = (50.0, 100.0, 200.0)
WARMUP_FACTORS = (0.0, 4.0, 16.0)  # the first frames' extra error variance (over 5 frames)
NOISE_TAUS = (0.3, 2.0, 6.5)  # 0.3: the network's error as white noise; 6.5: its fitted AR(1)


def image_size(row: dict[str, str]) -> tuple[int, int]:
    """The frame's size, from its ``L_e`` (the largest border offset over the height)."""
    offset = max(
        abs(float(row[f"model_y_{side}"]) - float(row[f"true_y_{side}"]))
        for side in ("left", "right")
    )
    height = round(offset / float(row["model_error"]))
    if height not in WIDTHS:
        raise ValueError(f"frames {height} px high: not a set this script knows ({WIDTHS})")
    return WIDTHS[height], height


def read_set(path: Path) -> dict[str, dict[str, list[Horizon]]]:
    """Per sequence: ``truth``, ``model`` and ``smoothed`` lines in the frames' pixels."""
    out: dict[str, dict[str, list[Horizon]]] = defaultdict(lambda: defaultdict(list))
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    width, height = image_size(rows[0])
    for row in rows:
        seq = out[row["sequence"]]
        for key, prefix in (("truth", "true"), ("model", "model"), ("smoothed", "model_smoothed")):
            line = Horizon(
                width, height, float(row[f"{prefix}_y_left"]), float(row[f"{prefix}_y_right"])
            )
            seq[key].append(line)
    return out


def intrinsics_of(seq: dict[str, list[Horizon]]) -> Intrinsics:
    """The service's default intrinsics for the sequence's frames."""
    first = seq["model"][0]
    return Intrinsics.default_for(first.width, first.height)


def pose_errors(seq: dict[str, list[Horizon]]) -> np.ndarray:
    """``(T, 2)``: the network's roll and pitch minus the truth's (degrees)."""
    k = intrinsics_of(seq)
    return np.array(
        [
            [a.roll_deg - b.roll_deg, a.pitch_deg - b.pitch_deg]
            for a, b in (
                (measure(m, k), measure(t, k))
                for m, t in zip(seq["model"], seq["truth"], strict=True)
            )
        ]
    )


def noise_fit(sets: dict[str, Any]) -> dict[str, float]:
    """The network's per-frame pose error sd around its per-sequence mean (degrees)."""
    residuals = [
        err - err.mean(axis=0)
        for name in AS_RECORDED
        for err in (pose_errors(seq) for seq in sets[name].values())
    ]
    stacked = np.concatenate(residuals)
    sd = np.sqrt((stacked**2).sum(axis=0) / (len(stacked) - len(residuals)))
    return {"noise_roll_sd_deg": float(sd[0]), "noise_pitch_sd_deg": float(sd[1])}


def noise_tau(sets: dict[str, Any]) -> dict[str, float]:
    """AR(1) time constant (frames) of the network's error on the validation drives as recorded."""
    num, den = np.zeros(2), np.zeros(2)
    for name in AS_RECORDED:
        for seq in sets[name].values():
            err = pose_errors(seq)
            err -= err.mean(axis=0)
            num += (err[1:] * err[:-1]).sum(axis=0)
            den += (err**2).sum(axis=0)
    rho = num / den
    return {"roll": float(-1 / np.log(rho[0])), "pitch": float(-1 / np.log(rho[1]))}


def warmup_profile(sets: dict[str, Any], names: tuple[str, ...]) -> np.ndarray:
    """``(10, 2)``: the network's squared pose error deviation in frames 0-1, 2-3, ... 18-19 over
    the variance of its frames 20 on, per angle, averaged over the sequences of at least 40 frames
    (how much worse the first frames are, while the recurrent state warms up)."""
    ratios = []
    for name in names:
        for seq in sets[name].values():
            err = pose_errors(seq)
            if len(err) >= 40:
                late = err[20:]
                ratios.append((err[:20] - late.mean(axis=0)) ** 2 / late.var(axis=0))
    stacked = np.stack(ratios)
    return np.stack([stacked[:, t : t + 2].mean(axis=(0, 1)) for t in range(0, 20, 2)])


def scores(sets: dict[str, Any], name: str, params: CalibrationParams) -> dict[str, Any]:
    """Raw, smoothed and calibrated AUC, A_TV and bias of one set; frames to settle per sequence."""
    errors: dict[str, list[list[float]]] = defaultdict(list)
    bias: dict[str, list[float]] = defaultdict(list)
    settle = []
    for seq in sets[name].values():
        calibrated, poses = calibrate_sequence(seq["model"], intrinsics_of(seq), params)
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
    sets = {n: read_set(args.results / n / "per_frame.csv") for n in VALIDATION + REPORT_ONLY}
    noise = noise_fit(sets)
    print("noise (validation drives as recorded):", {a: round(b, 3) for a, b in noise.items()})
    base = replace(
        CalibrationParams(),
        noise_roll_sd_deg=round(noise["noise_roll_sd_deg"], 2),
        noise_pitch_sd_deg=round(noise["noise_pitch_sd_deg"], 2),
    )
    print("noise time constant (lag-1 autocorrelation):", noise_tau(sets))
    for label, names in (("validation", VALIDATION), ("report-only", REPORT_ONLY)):
        profile = warmup_profile(sets, names)
        print(
            f"first frames' error over the later variance, {label} (roll/pitch, frames 0-1, "
            "2-3, ...): " + ", ".join(f"{r:.1f}/{p:.1f}" for r, p in profile)
        )
    choice = {}
    grid = product(MOUNT_TAUS, NOISE_TAUS, WARMUP_FACTORS, (False, True))
    for tau, noise_tau_frames, warmup, blend in grid:
        params = replace(
            base,
            time_constant_frames=tau,
            noise_roll_tau_frames=noise_tau_frames,
            noise_pitch_tau_frames=noise_tau_frames,
            warmup_var_factor=warmup,
            warmup_frames=5.0,
            blend_until_calibrated=blend,
        )
        aucs = [scores(sets, n, params)["calibrated"]["auc"] for n in VALIDATION]
        key = f"{tau:g}/{noise_tau_frames:g}/{warmup:g}/{blend}"
        choice[key] = (float(np.mean(aucs)), params)
        print(
            f"mount tau {tau:g}, noise tau {noise_tau_frames:g}, warm-up {warmup:g}, "
            f"blend {blend}: calibrated AUC "
            + " ".join(f"{a:.2f}" for a in aucs)
            + f", mean {np.mean(aucs):.2f}"
        )
    best = max(choice, key=lambda key: choice[key][0])
    params = choice[best][1]
    print(f"chosen (mount tau / noise tau / warm-up / blend): {best}")
    report = {}
    for name in VALIDATION + REPORT_ONLY:
        report[name] = scores(sets, name, params)
        row = report[name]
        cells = "  ".join(
            f"{m} {row[m]['auc']:.2f}/{row[m]['atv']:.2f}/{row[m]['bias_px']:+.2f}"
            for m in ("raw", "smoothed", "calibrated")
        )
        settled = [f for f in row["settle_frames"] if f is not None]
        span = f"{min(settled)}-{max(settled)}" if settled else "never"
        print(f"{name:24s} AUC/A_TV/bias px: {cells}  settle {span} frames")
    record = {
        key: scores(sets, "kitti0005", value[1])["calibrated"]["auc"]
        for key, value in choice.items()
    }
    print(
        "for the record, not used to choose: drive 0005 frames 0-49, calibrated AUC per grid "
        "point: " + ", ".join(f"{key} {auc:.2f}" for key, auc in record.items())
    )
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "noise": noise,
                    "choice": {key: value[0] for key, value in choice.items()},
                    "chosen": best,
                    "kitti0005_per_grid_point": record,
                    "report": report,
                },
                indent=1,
            )
        )


if __name__ == "__main__":
    main()
