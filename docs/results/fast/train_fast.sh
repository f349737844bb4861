#!/bin/bash
# Issue 31's fast model: fold recipe r6 (docs/results/folds/train_folds.sh: single_effnet from
# ImageNet, 320x96 letterbox, moment pooling) at twice its budget (24 epochs, 2880 steps), on
# data_cache/fast (docs/results/fast/build_fast.sh). The budget and the file that ships (the last
# weights, runs/fast/r6_all/last.pt) were fixed before the run; the --val sets only log progress.
# Usage: docs/results/fast/train_fast.sh [extra horizon-train args]; re-run to resume.
set -euo pipefail
cd "$(dirname "$0")/../../.."
source docs/results/fast/fast_data.sh  # F, D9, STEM, FAST_DATA, FAST_PROGRESS
# shellcheck disable=SC2086
exec .venv/bin/horizon train --batch-sequences 8 --clip-length 2 --clips-per-epoch 960 \
 --workers 1 --threads 1 --preload --cache-mb 1500 --bn freeze --clip-grad 5 \
 --optimizer adamw --weight-decay 0.01 --warmup-steps 50 --seed 3 --quiet --resume \
 --keep-epochs --checkpoint-minutes 5 --freeze-prefix $STEM \
 backbone._blocks.0. backbone._blocks.1. backbone._blocks.2. \
 --preset single_effnet --epochs 24 --lr 0.0005 --motion-from $D9 \
 --model-option input_width=320 input_height=96 fit=letterbox pool=moment \
 --data $FAST_DATA --val $FAST_PROGRESS \
 --out runs/fast/r6_all "$@"
