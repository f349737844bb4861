#!/bin/bash
# Exports the checkpoints the selection rule picked (docs/results/campaign.md) to the shipped files:
# models/default.onnx (+ int8 copy, qualified on the validation frames, never on test frames) and
# models/single.onnx. Parity is checked on KITTI frames with the state fed back.
#   DEFAULT=runs/campaign/default_s1/best.pt SINGLE=runs/campaign/twin_s1/best.pt docs/results/export_campaign.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
DEFAULT=${DEFAULT:?checkpoint of the default}
SINGLE=${SINGLE:?checkpoint of the twin}
K=data_cache/kitti/original O=data_cache/odometry/original
CALIBRATION="$K/2011_09_26_drive_0009,$K/2011_09_26_drive_0013:48,$O/odometry_06_image_0,data_cache/yud/train,data_cache/synth_train:96"
VALIDATION="data_cache/odometry/paper/odometry_04_image_2,data_cache/odometry04_remount_paper"
.venv/bin/horizon export --checkpoint "$DEFAULT" --out models/default.onnx --verify \
    --int8 --calibration "$CALIBRATION" --eval-frames "$VALIDATION" --threads 2
.venv/bin/horizon export --checkpoint "$SINGLE" --out models/single.onnx --verify --threads 2
