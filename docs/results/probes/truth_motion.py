"""Probe: how fast the true horizon moves in each recorded KITTI raw drive (OXTS only, no images).

For every OXTS packet of drives 0005, 0009 and 0013 (more packets than images: 154, 447, 144) the
camera-2 horizon is computed as the labels are, and its motion between adjacent frames reported per
50-frame window: the max horizon error between consecutive truths (normalised by the padded height,
380, as the 625x190 format does), and how much of the motion is vibration (the residual around a
5-frame centred mean, rms, same units). Drive 0005's frames 0-49 are a report-only set.

Usage: python docs/results/probes/truth_motion.py [--raw ../shared/data/kitti_raw]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from horizon.data.kitti import Calibration, drive_up_vectors
from horizon.geometry import Intrinsics, horizon_from_up, max_horizon_error

PADDED_HEIGHT = 380  # the paper format's height before its 0.5 scale


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--raw", type=Path, default=Path("../shared/data/kitti_raw"))
    args = parser.parse_args()
    date = args.raw / "2011_09_26"
    calibration = Calibration.from_folder(date)
    width, height = calibration.image_size
    intrinsics = Intrinsics.from_matrix(calibration.K)
    for drive in ("0005", "0009", "0013"):
        ups = drive_up_vectors(date / f"2011_09_26_drive_{drive}_sync")
        lines = [horizon_from_up(up, intrinsics, width, height) for up in ups]
        step = np.array(
            [
                max_horizon_error(a, b) * height / PADDED_HEIGHT
                for a, b in zip(lines[1:], lines[:-1], strict=True)
            ]
        )
        ends = np.array([[h.y_at(0.0), h.y_at(float(width))] for h in lines]) / PADDED_HEIGHT
        kernel = np.ones(5) / 5
        low = np.stack([np.convolve(ends[:, i], kernel, mode="same") for i in range(2)], 1)
        vibration = (ends - low)[2:-2]
        print(f"drive {drive}: {len(ups)} packets, mean step {step.mean():.2e}")
        for start in range(0, len(ups), 50):
            window = step[start : start + 49]
            shake = vibration[max(start - 2, 0) : start + 48]
            if len(window) >= 10:
                print(
                    f"  frames {start}-{start + 49}: step {window.mean():.2e}, "
                    f"vibration rms {np.sqrt((shake**2).mean()):.2e}"
                )


if __name__ == "__main__":
    main()
