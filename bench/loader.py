"""Training-loader throughput: clips/s and frames/s of ClipDataset through a DataLoader.

Runs the same dataset with 0, 1 and 2 worker processes side by side (448x224 input, S = 4 by
default) and prints one JSON object and a table, first decoding every frame each time (cache off: the
cold first epoch), then with the frames preloaded into the dataset's cache before the workers fork. Without ``--data`` it uses the training mix from
``data_cache/`` (KITTI drive 0009 in the paper format, KITTI 0009 original frames rotated on the fly,
York Urban training half rotated on the fly) when present, else a small generated dataset.

    .venv/bin/python bench/loader.py [--data SPEC ...] [--clips 96] [--batch 4]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from horizon.data.datasets import ClipDataset, parse_spec
from horizon.data.labels import FrameLabel, write_labels
from horizon.geometry import Intrinsics, Pose, horizon_from_pose

REPO = Path(__file__).resolve().parents[1]
DEFAULT_MIX = [
    "data_cache/kitti/paper/2011_09_26_drive_0009:1",
    "rotate:data_cache/kitti/original/2011_09_26_drive_0009:1",
    "rotate:data_cache/yud/train:1",
]


def generated_dataset(root: Path) -> list[str]:
    """Two 40-frame sequences of 625x190 noise frames with plausible labels."""
    rng = np.random.default_rng(0)
    k = Intrinsics(360.0, 360.0, 312.0, 95.0)
    for s in range(2):
        folder = root / f"seq{s}"
        folder.mkdir(parents=True)
        labels = []
        for t in range(40):
            pose = Pose(0.1 * t, -0.05 * t)
            name = f"{t:04d}.png"
            cv2.imwrite(str(folder / name), rng.integers(0, 256, (190, 625, 3), dtype=np.uint8))
            labels.append(
                FrameLabel.from_geometry(
                    name, horizon_from_pose(pose, k, 625, 190), k, -pose.up(), f"seq{s}", t, "gen"
                )
            )
        write_labels(folder, labels)
    return [str(root)]


def measure(dataset: ClipDataset, workers: int, batch: int, clips: int) -> dict[str, float]:
    loader = torch.utils.data.DataLoader(
        dataset,
        batch_size=batch,
        shuffle=False,
        num_workers=workers,
        persistent_workers=False,
        prefetch_factor=4 if workers else None,
    )
    start = time.perf_counter()
    first = None
    seen = 0
    for batch_items in loader:
        if first is None:
            first = time.perf_counter() - start
        seen += int(batch_items["frames"].shape[0])
        if seen >= clips:
            break
    elapsed = time.perf_counter() - start
    frames = seen * dataset.clip_length
    return {
        "workers": workers,
        "clips": seen,
        "seconds": round(elapsed, 3),
        "first_batch_s": round(first or 0.0, 3),
        "clips_per_s": round(seen / elapsed, 2),
        "frames_per_s": round(frames / elapsed, 1),
        "ms_per_frame_per_worker": round(1000 * elapsed * max(workers, 1) / frames, 2),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", nargs="*", default=None, help="data specs (default: the mix)")
    parser.add_argument("--width", type=int, default=448)
    parser.add_argument("--height", type=int, default=224)
    parser.add_argument("--clip-length", type=int, default=4)
    parser.add_argument("--clips", type=int, default=96, help="clips per measurement")
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--workers", type=int, nargs="*", default=[0, 1, 2])
    parser.add_argument("--no-augment", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        if args.data is not None:
            specs = [parse_spec(s) for s in args.data]
        else:
            specs = [parse_spec(s) for s in DEFAULT_MIX]
            specs = [dataclasses.replace(s, path=REPO / s.path) for s in specs]
            if not all(s.path.exists() for s in specs):
                specs = [parse_spec(s) for s in generated_dataset(Path(tmp))]

        def dataset(cache_mb: float) -> ClipDataset:
            return ClipDataset(
                specs,
                args.clip_length,
                args.width,
                args.height,
                augment=not args.no_augment,
                seed=0,
                clips_per_epoch=max(args.clips, 1) * 2,
                cache_mb=cache_mb,
            )

        rows = []
        # Without the frame cache every frame is decoded each time (the cold first epoch).
        for workers in args.workers:
            rows.append({"cache": "off", **measure(dataset(0), workers, args.batch, args.clips)})
        warm = dataset(1024)
        start = time.perf_counter()
        cached = warm.preload()  # before the workers fork, so they share the decoded frames
        preload_s = time.perf_counter() - start
        for workers in args.workers:
            rows.append({"cache": "preloaded", **measure(warm, workers, args.batch, args.clips)})
    result = {
        "input": f"{args.width}x{args.height}",
        "clip_length": args.clip_length,
        "batch": args.batch,
        "augment": not args.no_augment,
        "data": [str(s) for s in specs],
        "cpus": len(os.sched_getaffinity(0)),
        "preloaded_frames": cached,
        "preload_s": round(preload_s, 2),
        "rows": rows,
    }
    print(json.dumps(result))
    print()
    print("| frame cache | workers | clips/s | frames/s | first batch (s) | ms/frame/worker |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['cache']} | {r['workers']} | {r['clips_per_s']} | {r['frames_per_s']} | "
            f"{r['first_batch_s']} | {r['ms_per_frame_per_worker']} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
