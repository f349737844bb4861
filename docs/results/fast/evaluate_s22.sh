#!/bin/bash
# Scores campaign stage 22 (issue 31's fast-model candidate; rule in docs/results/campaign.md,
# written before its run): the EMA file of its last epoch against the served default on the four
# real validation sets of the stage-11 rule, then on the report-only sets (after the decision is
# read from the first four). Tables go to docs/results/fast/s22/<set>/ (metrics.json, table.md).
# Usage: docs/results/fast/evaluate_s22.sh [validation|report|all]   (default: all)
set -euo pipefail
cd "$(dirname "$0")/../../.."
CANDIDATE=${CANDIDATE:-runs/campaign/default_s22/epochs/epoch_006_ema.pt}
OUT=docs/results/fast/s22
VALIDATION=(kitti0013=data_cache/kitti/paper/2011_09_26_drive_0013
            kitti0013_remount8=data_cache/kitti0013_remount8_paper
            odometry04=data_cache/odometry/paper/odometry_04_image_2
            odometry04_remount12=data_cache/odometry04_remount12_paper)
REPORT=(kitti0005=data_cache/kitti/paper/2011_09_26_drive_0005
        kitti0005_remount=data_cache/kitti0005_remount_paper
        kitti0005_16x9=data_cache/kitti/original_16x9/2011_09_26_drive_0005
        yud_test=data_cache/yud/test synth_test=data_cache/synth_test)
case ${1:-all} in
  validation) sets=("${VALIDATION[@]}");;
  report) sets=("${REPORT[@]}");;
  all) sets=("${VALIDATION[@]}" "${REPORT[@]}");;
  *) echo "usage: $0 [validation|report|all]" >&2; exit 2;;
esac
for item in "${sets[@]}"; do
  name=${item%%=*} data=${item#*=} run=runs/fast/s22/${item%%=*}
  .venv/bin/horizon evaluate --model "$CANDIDATE" --name "s22 320x96" \
    --compare "served default=models/default.onnx" --data "$data" --out "$run" \
    --title "stage 22: $name" --max-plots 0 --prediction-cache runs/prediction_cache \
    --threads "${THREADS:-1}"
  mkdir -p "$OUT/$name" && cp "$run/metrics.json" "$run/table.md" "$OUT/$name/"
done
