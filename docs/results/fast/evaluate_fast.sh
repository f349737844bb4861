#!/bin/bash
# Issue 31: the fast model (runs/fast/r6_all/last.pt, docs/results/fast/train_fast.sh) and the
# served default on the default's validation and report-only sets, each with the service's rows
# (calibrated, + edges, + edges + motion), into runs/fast/eval/{NAME,default}/SET/; then a table.
# Usage: docs/results/fast/evaluate_fast.sh [FAST_MODEL [NAME]]   (needs docs/results/build_data.sh)
# NAME defaults to "fast"; session 21 added the 16:9 crops (the README's and service_check's).
# A third argument "reuse-default" keeps the default's rows already in runs/fast/eval/default/
# (session 22; re-run without it after any change to the evaluation or the service's geometry).
set -euo pipefail
cd "$(dirname "$0")/../../.."
FAST=${1:-runs/fast/r6_all/last.pt}
NAME=${2:-fast}
MODELS="$NAME default"
[ "${3:-}" = reuse-default ] && MODELS=$NAME
SETS="kitti/paper/2011_09_26_drive_0013 odometry/paper/odometry_04_image_2 kitti0013_remount8_paper
 odometry04_remount12_paper kitti/paper/2011_09_26_drive_0005 kitti0005_remount_paper yud/test
 kitti/original_16x9/2011_09_26_drive_0013 odometry/original_16x9/odometry_04_image_2
 kitti0013_remount8_16x9 odometry04_remount12_16x9 kitti/original_16x9/2011_09_26_drive_0005"
for model in $MODELS; do
  path=$FAST; [ "$model" = default ] && path=models/default.onnx
  for set in $SETS; do
    .venv/bin/horizon evaluate --model "$path" --data "data_cache/$set" --max-plots 0 --threads 2 \
      --out "runs/fast/eval/$model/${set//\//_}" --prediction-cache runs/fast/eval/predictions > /dev/null
  done
done
.venv/bin/python - "$SETS" "$NAME" <<'PY'
import json, sys
print("| set | " + " | ".join(f"{m} {r}" for m in (sys.argv[2], "default") for r in ("raw", "+e+m+cal")) + " |")
print("|---" * 5 + "|")
for s in sys.argv[1].split():
    cells = []
    for m in (sys.argv[2], "default"):
        d = json.load(open(f"runs/fast/eval/{m}/{s.replace('/', '_')}/metrics.json"))["methods"]
        cells += [f"{100 * d['model']['auc_horizon']:.2f}",
                  f"{100 * d['model_calibrated_motion']['auc_horizon']:.2f}" if "model_calibrated_motion" in d else "—"]
    print(f"| {s} | " + " | ".join(cells) + " |")
PY
