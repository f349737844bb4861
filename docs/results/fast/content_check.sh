#!/bin/bash
# Scores campaign stage 24 (rule in docs/results/campaign.md, written before its run): the served
# weights unchanged, exported content-shaped with an area rule (a57344: 448x128 on KITTI; a30720:
# 320x96), streamed the service's way (service_check.py) beside models/default.onnx on the same
# frames. Validation sets first (the decision), then the report-only sets.
# Output: docs/results/fast/s24/<phase>_<model>.txt. Usage: content_check.sh [validation|report|all]
set -euo pipefail
cd "$(dirname "$0")/../../.."
R=runs/fast/s24 OUT=docs/results/fast/s24 PY=.venv/bin/python
mkdir -p "$R" "$OUT"
[ -f $R/default_recovered.pt ] ||
  $PY -m model_export.recover models/default.onnx --out $R/default_recovered.pt
for target in 57344 30720; do
  [ -f $R/a$target.onnx ] || .venv/bin/horizon export --checkpoint $R/default_recovered.pt \
    --out $R/a$target.onnx --content-shaped --shape-mode area --shape-target $target
done
VALIDATION=(data_cache/kitti/paper/2011_09_26_drive_0013 data_cache/kitti0013_remount8_paper
            data_cache/odometry/paper/odometry_04_image_2 data_cache/odometry04_remount12_paper)
REPORT=(data_cache/kitti/paper/2011_09_26_drive_0005 data_cache/kitti0005_remount_paper
        data_cache/kitti/original_16x9/2011_09_26_drive_0005 data_cache/yud/test data_cache/synth_test)
phases=${1:-all}
for phase in validation report; do
  [ "$phases" = all ] || [ "$phases" = $phase ] || continue
  if [ $phase = validation ]; then sets=("${VALIDATION[@]}"); else sets=("${REPORT[@]}"); fi
  for model in models/default.onnx $R/a57344.onnx $R/a30720.onnx; do
    name=$(basename "$model" .onnx)
    echo "# $model" > "$OUT/${phase}_$name.txt"
    $PY docs/results/calibration/service_check.py "${sets[@]}" --model "$model" \
      | tee -a "$OUT/${phase}_$name.txt"
  done
done
