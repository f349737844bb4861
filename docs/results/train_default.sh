#!/bin/bash
# The shipped default model and its single-frame twin (docs/training_plan.md), stage 1; stage 2
# below. Run from anywhere; re-run to resume.
cd /work/main
MIX="data_cache/synth_train:0.45 data_cache/kitti/original/2011_09_26_drive_0009:0.08 data_cache/kitti/original_16x9/2011_09_26_drive_0009:0.05 rotate:data_cache/kitti/original/2011_09_26_drive_0009:0.12 rotate:data_cache/kitti/original_16x9/2011_09_26_drive_0009:0.05 rotate:data_cache/yud/train:0.25"
FREEZE="backbone._conv_stem backbone._bn0 backbone._blocks.0. backbone._blocks.1. backbone._blocks.2."
COMMON="--data $MIX --batch-sequences 4 --clip-length 4 --workers 1 --threads 1 --preload --cache-mb 800 --bn freeze --freeze-prefix $FREEZE --clip-grad 5 --val data_cache/synth_val --val-max-sequences 3 --optimizer adamw --lr 0.0005 --weight-decay 0.01 --warmup-steps 50 --resume"
nohup .venv/bin/horizon train --preset tchl_effnet $COMMON --epochs 12 --clips-per-epoch 480 --fit-minutes 54 --max-minutes 58 --out runs/tchl_effnet >> runs/tchl_effnet.out 2>&1 &
nohup .venv/bin/horizon train --preset single_effnet $COMMON --epochs 8 --clips-per-epoch 480 --fit-minutes 34 --max-minutes 38 --out runs/single_effnet >> runs/single_effnet.out 2>&1 &

# Stage 2 (session 2): start when both stage-1 runs have ended; the shipped default is
# runs/tchl_effnet_s2/last.pt, the twin stays at stage 1 (chosen on validation, docs/results/README.md).
wait
MIX2="data_cache/synth_train:0.35 data_cache/kitti/original/2011_09_26_drive_0009:0.12 data_cache/kitti/original_16x9/2011_09_26_drive_0009:0.08 rotate:data_cache/kitti/original/2011_09_26_drive_0009:0.12 rotate:data_cache/kitti/original_16x9/2011_09_26_drive_0009:0.08 rotate:data_cache/yud/train:0.25"
FREEZE="backbone._conv_stem backbone._bn0 backbone._blocks.0. backbone._blocks.1. backbone._blocks.2."
COMMON2="--data $MIX2 --batch-sequences 2 --clip-length 8 --workers 1 --threads 1 --preload --cache-mb 800 --bn freeze --freeze-prefix $FREEZE --clip-grad 5 --val data_cache/synth_val --val-max-sequences 6 --optimizer adamw --lr 0.0003 --weight-decay 0.01 --warmup-steps 30 --seed 1 --resume"
nohup .venv/bin/horizon train --preset tchl_effnet $COMMON2 --init-from runs/tchl_effnet/last.pt --epochs 6 --clips-per-epoch 480 --fit-minutes 52 --max-minutes 56 --out runs/tchl_effnet_s2 >> runs/tchl_effnet_s2.out 2>&1 &
nohup .venv/bin/horizon train --preset single_effnet $COMMON2 --init-from runs/single_effnet/last.pt --epochs 6 --clips-per-epoch 480 --fit-minutes 52 --max-minutes 56 --out runs/single_effnet_s2 >> runs/single_effnet_s2.out 2>&1 &
