#!/bin/bash
# Stage 23's reference (docs/results/campaign.md): the QAT trunk calibrated and frozen but not
# fine-tuned, i.e. post-training quantisation of the whole trunk by the same scheme. run_qat.sh's
# settings stopped after one step at the warm-up's first rate (1.25e-7, which moves no weight by a
# rounding step), exported from that step's weights and scored on the same five sets.
set -euo pipefail
cd "$(dirname "$0")/../../.."
source docs/results/stage5_sets.sh  # K, O, OP, MIX5, VAL5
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
