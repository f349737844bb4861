"""Probe: the road's roll and pitch deviation as an AR(1) process, from recorded OXTS (no images).

For every OXTS packet of the recorded KITTI raw drives (as ``truth_motion.py`` reads them, through
``horizon.data.kitti.drive_up_vectors``), the camera-2 roll and pitch; per drive its mean is the
mount and the rest the road's deviation. Pooled over the drives: the deviation's sd and its lag-1
autocorrelation ``rho``, as the AR(1) time constant ``tau = -1 / ln(rho)`` in frames (10 Hz). These
are ``horizon.calibration.CalibrationParams``' road parameters. Drive 0005 is report-only: it is
printed, not pooled. Drives with fewer than 20 packets are skipped (a partial copy).

Usage: python docs/results/probes/road_motion.py [--raw ../shared/data/kitti_raw] [--more DIR...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from horizon.data.kitti import drive_up_vectors
from horizon.geometry import Pose

REPORT_ONLY = ("2011_09_26_drive_0005_sync",)
MIN_PACKETS = 20


def deviations(drive: Path) -> np.ndarray:
    """``(N, 2)``: roll and pitch (degrees) minus their drive mean."""
    poses = np.array(
        [[p.roll_deg, p.pitch_deg] for p in map(Pose.from_up, drive_up_vectors(drive))]
    )
    return poses - poses.mean(axis=0)


def ar1(parts: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, int]:
    """Pooled sd and AR(1) time constant (frames) of the deviations, and the packet count."""
    num = sum((d[1:] * d[:-1]).sum(axis=0) for d in parts)
    den = sum((d[:-1] ** 2).sum(axis=0) for d in parts)
    count = sum(len(d) for d in parts)
    sd = np.sqrt(sum((d**2).sum(axis=0) for d in parts) / (count - len(parts)))
    rho = np.clip(num / den, 1e-6, 1 - 1e-6)
    return sd, -1.0 / np.log(rho), count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--raw", type=Path, default=Path("../shared/data/kitti_raw"))
    parser.add_argument(
        "--more", type=Path, nargs="*", default=[Path("../shared/data/kitti_more/raw")]
    )
    args = parser.parse_args()
    drives = sorted(
        d
        for root in [args.raw, *args.more]
        if root.is_dir()
        for d in root.glob("*/*_sync")
        if (d / "oxts" / "data").is_dir()
    )
    pooled = []
    for drive in drives:
        packets = len(list((drive / "oxts" / "data").glob("*.txt")))
        if packets < MIN_PACKETS:
            continue
        dev = deviations(drive)
        sd, tau, _ = ar1([dev])
        note = " (report-only: not pooled)" if drive.name in REPORT_ONLY else ""
        print(
            f"{drive.name}: {packets} packets, roll sd {sd[0]:.2f} deg tau {tau[0]:.1f}, "
            f"pitch sd {sd[1]:.2f} deg tau {tau[1]:.1f}{note}"
        )
        if not note:
            pooled.append(dev)
    if not pooled:
        raise SystemExit("no drive with enough OXTS packets")
    sd, tau, count = ar1(pooled)
    print(
        f"pooled over {len(pooled)} drives, {count} packets: road roll sd {sd[0]:.2f} deg, tau "
        f"{tau[0]:.1f} frames; pitch sd {sd[1]:.2f} deg, tau {tau[1]:.1f} frames"
    )


if __name__ == "__main__":
    main()
