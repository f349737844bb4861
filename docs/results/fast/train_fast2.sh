#!/bin/bash
# Issue 31, session 21: the served default's own weights (naive_effnet, recovered from
# models/default.onnx into runs/fast/s24/default_recovered.pt) fine-tuned at a 320x96 letterbox on
# the fast model's data (docs/results/fast/build_fast.sh), 24 epochs of 60 steps (1,440 steps of
# 8 clips x 4 frames, the r6 fast model's 46k frames). Two peak rates, fixed before either ran:
#   docs/results/fast/train_fast2.sh f2 1e-4     docs/results/fast/train_fast2.sh f3 3e-5
# The file is the last weights (runs/fast/NAME/last.pt); the --val sets only log progress.
# Re-run the same line to resume.
set -euo pipefail
cd "$(dirname "$0")/../../.."
name=$1 lr=$2; shift 2
INIT=runs/fast/s24/default_recovered.pt
[ -f "$INIT" ] || .venv/bin/python -m model_export.recover models/default.onnx --out "$INIT"
source docs/results/fast/fast_data.sh  # F, D9, STEM, FAST_DATA, FAST_PROGRESS
# shellcheck disable=SC2086
exec .venv/bin/horizon train --batch-sequences 8 --clip-length 4 --clips-per-epoch 480 \
 --workers 1 --threads 1 --preload --cache-mb 1500 --bn freeze-all --clip-grad 5 \
 --optimizer adamw --weight-decay 0.01 --warmup-steps 20 --seed 5 --quiet --resume \
 --keep-epochs --checkpoint-minutes 5 --freeze-prefix $STEM \
 backbone._blocks.0. backbone._blocks.1. backbone._blocks.2. \
 --preset naive_effnet --epochs 24 --lr "$lr" --state-reset 0.05 --motion-from $D9 \
 --init-from "$INIT" --model-option input_width=320 input_height=96 \
 --data $FAST_DATA --val $FAST_PROGRESS \
 --out "runs/fast/$name" "$@"
