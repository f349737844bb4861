#!/bin/bash
# The paper-faithful ResNet18 presets from random init (issue 11): the same data as stage 2 of the
# default model, both runs side by side, one thread each. Run from anywhere; re-run to resume.
cd "$(dirname "$0")/../.."
MIX="data_cache/synth_train:0.35 data_cache/kitti/original/2011_09_26_drive_0009:0.12 data_cache/kitti/original_16x9/2011_09_26_drive_0009:0.08 rotate:data_cache/kitti/original/2011_09_26_drive_0009:0.12 rotate:data_cache/kitti/original_16x9/2011_09_26_drive_0009:0.08 rotate:data_cache/yud/train:0.25"
COMMON="--data $MIX --batch-sequences 4 --clip-length 4 --workers 1 --threads 1 --preload --cache-mb 800 --bn train --clip-grad 5 --val data_cache/synth_val --val-max-sequences 4 --optimizer adamw --lr 0.0005 --weight-decay 0.01 --warmup-steps 50 --seed 2 --resume"
nohup .venv/bin/horizon train --preset tchl_resnet18 $COMMON --epochs 8 --clips-per-epoch 320 --fit-minutes ${MINUTES:-62} --max-minutes $(( ${MINUTES:-62} + 5 )) --out runs/tchl_resnet18 >> runs/tchl_resnet18.out 2>&1 &
nohup .venv/bin/horizon train --preset single_resnet18 $COMMON --epochs 8 --clips-per-epoch 320 --fit-minutes ${MINUTES:-62} --max-minutes $(( ${MINUTES:-62} + 5 )) --out runs/single_resnet18 >> runs/single_resnet18.out 2>&1 &
