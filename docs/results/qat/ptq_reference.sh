#!/bin/bash
# Stage 23's reference (docs/results/campaign.md): the QAT trunk calibrated and frozen but not
# fine-tuned, i.e. post-training quantisation of the whole trunk by the same scheme. run_qat.sh's
# settings stopped after one step at the warm-up's first rate (1.25e-7, which moves no weight by a
# rounding step), exported from that step's weights and scored on the same five sets.
set -euo pipefail
cd "$(dirname "$0")/../../.."
K=data_cache/kitti/original O=data_cache/odometry/original OP=data_cache/odometry/paper
MIX5="data_cache/synth_train:0.15 $K/2011_09_26_drive_0009:0.05 $O/odometry_06_image_0:0.04 \
 rotate:$K/2011_09_26_drive_0009:0.16 rotate:${K}_16x9/2011_09_26_drive_0009:0.07 \
 rotate:$O/odometry_06_image_0:0.16 rotate:${O}_16x9/odometry_06_image_0:0.07 \
 rotate:data_cache/yud/train:0.30"
VAL5="data_cache/kitti/paper/2011_09_26_drive_0013 data_cache/kitti0013_remount_paper \
 $OP/odometry_04_image_2 data_cache/odometry04_remount_paper data_cache/synth_val"
RUN=runs/qat/default_ptq
INIT=runs/qat/default_recovered.pt
[ -f "$INIT" ] || .venv/bin/python -m model_export.recover models/default.onnx --out "$INIT"
# shellcheck disable=SC2086
.venv/bin/horizon train --preset naive_effnet --init-from "$INIT" --qat --qat-calibration-steps 16 \
    --data $MIX5 --val data_cache/synth_val --val-max-sequences 1 --epochs 3 --clips-per-epoch 60 \
    --batch-sequences 2 --clip-length 8 --optimizer adamw --lr 0.0000125 --warmup-steps 13 \
    --weight-decay 0.01 --clip-grad 5 --state-reset 0.05 --seed 31 --workers 1 --threads 1 \
    --preload --cache-mb 1500 --quiet --max-steps 1 --out "$RUN"
.venv/bin/horizon export --checkpoint "$RUN/last.pt" --out runs/qat/default_ptq.onnx --verify \
    --threads 1
for data in $VAL5; do
    .venv/bin/horizon evaluate --model runs/qat/default_ptq.onnx --name ptq_int8 \
        --compare fp32=models/default.onnx --data "$data" --out "runs/qat/eval_ptq/$(basename "$data")" \
        --max-plots 0 --threads 1 --prediction-cache runs/prediction_cache
done
