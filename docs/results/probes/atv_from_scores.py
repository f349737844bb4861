"""A_TV and mean L_e per validation set from ``horizon validate --per-frame --json`` files (what
``docs/results/score_candidates.sh`` writes and ``plot_campaign.py`` copies to
``docs/results/training/campaign_<run>_scores.json.gz``). Session 11.

    .venv/bin/python docs/results/probes/atv_from_scores.py SCORES.json[.gz] ...
"""

from __future__ import annotations

import gzip
import json
import sys
from pathlib import Path

import numpy as np

from horizon.metrics import average_total_variation

SHORT = {
    "data_cache/kitti/paper/2011_09_26_drive_0013": "0013",
    "data_cache/kitti0013_remount8_paper": "0013x8",
    "data_cache/odometry/paper/odometry_04_image_2": "04",
    "data_cache/odometry04_remount12_paper": "04x12",
    "data_cache/synth_val": "synth",
}


def main(paths: list[str]) -> None:
    for path in paths:
        data = Path(path).read_bytes()
        for item in json.loads(gzip.decompress(data) if path.endswith(".gz") else data):
            cells = []
            for name, sequences in item["errors"].items():
                if name not in SHORT:
                    continue
                atv = average_total_variation(list(sequences.values()))
                mean = float(np.mean(np.concatenate([np.asarray(v) for v in sequences.values()])))
                cells.append(f"{SHORT[name]} A_TV {1e3 * atv:.2f}e-3 L_e {mean:.4f}")
            print(item["checkpoint"], " | ".join(cells))


if __name__ == "__main__":
    main(sys.argv[1:])
