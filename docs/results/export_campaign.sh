#!/bin/bash
# Exports the checkpoints the selection rule picked (docs/results/campaign.md) to OUT/default.onnx
# (+ int8 copy, calibrated on training frames and qualified on the validation frames, never on test
# frames) and OUT/single.onnx; OUT defaults to models/, the shipped files. Parity is checked on KITTI
# frames with the state fed back. int8 keeps the first 16 or 24 convolutions fp32 (session 12: int8
# of everything lost 4.71 points on the validation frames; docs/results/probes/int8_exclude.py).
#   DEFAULT=runs/campaign/default_s5/best.pt SINGLE=runs/campaign/twin_s5/best.pt [OUT=dir] \
#     [STAGE=s4|s5] docs/results/export_campaign.sh   (STAGE picks the calibration and
#     qualification frames; default s5)
set -euo pipefail
cd "$(dirname "$0")/../.."
DEFAULT=${DEFAULT:?checkpoint of the default}
SINGLE=${SINGLE:?checkpoint of the twin}
OUT=${OUT:-models}
K=data_cache/kitti/original OP=data_cache/odometry/paper
O=data_cache/odometry/original
case ${STAGE:-s5} in
  # stage 4: calibration from its training data (the 2011_09_26 mount), qualification on its
  # validation data (the 2011_09_30 mount)
  s4) CALIBRATION="$K/2011_09_26_drive_0009,$K/2011_09_26_drive_0013:64,data_cache/yud/train,data_cache/synth_train:96"
      VALIDATION="$OP/odometry_04_image_2,$OP/odometry_06_image_0,data_cache/odometry04_remount_paper,data_cache/odometry06_remount_paper";;
  # stage 5: calibration from its training data (drive 0009, sequence 06), qualification on its
  # real validation data (drive 0013 and sequence 04, as recorded and re-mounted)
  s5) CALIBRATION="$K/2011_09_26_drive_0009,$O/odometry_06_image_0,data_cache/yud/train,data_cache/synth_train:96"
      VALIDATION="data_cache/kitti/paper/2011_09_26_drive_0013,data_cache/kitti0013_remount_paper,$OP/odometry_04_image_2,data_cache/odometry04_remount_paper";;
  *) echo "unknown STAGE ${STAGE}" >&2; exit 2;;
esac
mkdir -p "$OUT"
.venv/bin/horizon export --checkpoint "$DEFAULT" --out "$OUT/default.onnx" --verify \
    --int8 --int8-calibration minmax --int8-fp32-first 16 24 \
    --calibration "$CALIBRATION" --eval-frames "$VALIDATION" --threads 2
.venv/bin/horizon export --checkpoint "$SINGLE" --out "$OUT/single.onnx" --verify --threads 2
