#!/bin/bash
# Issue 15's training campaign (split and selection rule: docs/results/campaign.md). Re-run with the
# same arguments to resume a run (--resume). Usage: train_campaign.sh RUN [extra horizon-train args]
#   RUN: default (tchl_effnet), twin (single_effnet): stem + blocks 0-2 frozen, every BatchNorm frozen
#   (stage 1 weights: python -m model_export.recover \
#    "$(python docs/results/campaign_files.py stage1_default.onnx)" --out runs/stage1/default.pt,
#    and stage1_single.onnx -> runs/stage1/single.pt; both left the tree, issue 32)
#   The first probes (freeze through block 2 or 10, backbone BatchNorm frozen only) were
#   default_a / default_b / twin_a with --bn freeze (docs/results/campaign.md).
set -euo pipefail
cd "$(dirname "$0")/../.."
K=data_cache/kitti/original O=data_cache/odometry/original
MIX="data_cache/synth_train:0.15 \
 $K/2011_09_26_drive_0009:0.03 $K/2011_09_26_drive_0013:0.04 $O/odometry_06_image_0:0.03 \
 rotate:$K/2011_09_26_drive_0009:0.11 rotate:${K}_16x9/2011_09_26_drive_0009:0.05 \
 rotate:$K/2011_09_26_drive_0013:0.15 rotate:${K}_16x9/2011_09_26_drive_0013:0.07 \
 rotate:$O/odometry_06_image_0:0.11 rotate:${O}_16x9/odometry_06_image_0:0.05 \
 rotate:data_cache/yud/train:0.21"
VAL="data_cache/odometry/paper/odometry_04_image_2 data_cache/odometry04_remount_paper data_cache/synth_val"
# Stage 4 (session 4): each camera mount on one side of the split. Training sees only the
# 2011_09_26 mount (drives 0009, 0013), York Urban and synthetic drives; validation is the other
# mount, sequences 04 and 06 as recorded and re-mounted, plus synth_val (docs/results/campaign.md).
MIX4="data_cache/synth_train:0.15 $K/2011_09_26_drive_0009:0.04 $K/2011_09_26_drive_0013:0.05 \
 rotate:$K/2011_09_26_drive_0009:0.16 rotate:${K}_16x9/2011_09_26_drive_0009:0.07 \
 rotate:$K/2011_09_26_drive_0013:0.20 rotate:${K}_16x9/2011_09_26_drive_0013:0.09 \
 rotate:data_cache/yud/train:0.24"
OP=data_cache/odometry/paper
VAL4="$OP/odometry_04_image_2 $OP/odometry_06_image_0 data_cache/odometry04_remount_paper \
 data_cache/odometry06_remount_paper data_cache/synth_val"
S4="--lr 0.0001 --warmup-steps 50 --epochs 14 --clips-per-epoch 240 --checkpoint-minutes 5"
# Stage 5 (session 4, continued next session): both mounts on both sides, each drive on one side.
# Train: drive 0009 (2011_09_26) and sequence 06 (2011_09_30); validate: drive 0013 (2011_09_26)
# and sequence 04 (2011_09_30), as recorded and re-mounted, plus synth_val.
source docs/results/stage5_sets.sh  # K, O, OP, MIX5, VAL5
S5="--lr 0.0001 --warmup-steps 50 --epochs 8 --clips-per-epoch 240 --checkpoint-minutes 5"
# Stage 5b (session 5): the same split and score; 4x the clips per step (B = 8, so a step mixes
# both mounts' clips instead of at most two sources) and a moving average of the weights.
S5B="--lr 0.0001 --warmup-steps 13 --epochs 8 --clips-per-epoch 240 --checkpoint-minutes 5 \
 --batch-sequences 8 --ema 0.98"
# Stage 6 (session 6): as 5b at a quarter of the peak lr over a 6-epoch cosine; candidates are
# averaged weights only, scored by the worst real validation set (docs/results/campaign.md).
S6="$S5B --lr 0.000025 --epochs 6"  # a later flag wins
# Stage 7 (started session 6, to be resumed): stage 6's settings over a 12-epoch cosine.
S7="$S6 --epochs 12"
# Stage 8 (session 7): the stage-7 settings on 24-frame clips (3 per step, 72 frames, 30 steps an
# epoch), 8 epochs, fine-tuning the stage-6 pick: past its 8-frame training clips the state costs
# the temporal model roll and drifts on the level camera (docs/results/campaign.md, stage 8).
S8="$S7 --epochs 8 --clip-length 24 --batch-sequences 3 --clips-per-epoch 90"
S6_PICK=runs/campaign/default_s6/epochs/epoch_005_ema.pt
# Stage 9 (session 8): stage 8 exactly (same init, seed, clips) plus random state resets (each
# frame's state zeroed with probability 0.05): past frame 16 the state erodes the roll the
# temporal default recovered at its first frames (docs/results/campaign.md, stage 9).
S9="$S8 --state-reset 0.05"
# Stage 10 (session 9): stage 9's settings for a naive-residual temporal network (Y = W*H + X)
# started from the shipped twin, W at zero: it starts as the twin exactly, so the state can only
# add to the twin's accuracy (docs/results/campaign.md, stage 10).
TWIN_S9_PICK=runs/campaign/twin_s6/epochs/epoch_006_ema.pt
S10="$S9"
# Stage 11 (session 9): the same start with the twin's own recipe (stage 6's settings: 8 clips of 8
# frames a step, 6 epochs) plus the resets: stage 10 minus its 24-frame clips.
S11="$S6 --state-reset 0.05"
# Stage 12 (session 10): a second cosine on stage 11's pick (the served default from session 10),
# half its peak lr, new clips (seed 12): does more compute at a low rate still help?
S11_PICK=runs/campaign/default_s11/epochs/epoch_006_ema.pt
S12="$S11 --lr 0.0000125 --seed 12"
# Stage 13 (session 10): stage 12 exactly, its ConvLSTMs at 40x the rate (peak 5e-4): after stage
# 11 their output projections were still ~0 (norm 0.015), so the state added nothing to the twin.
S13="$S12 --lr-scale lstm.=40"
# Stage 14 (session 10): the served stage-12 pick on stage 8's 24-frame clips (3 a step), stage 13's
# rates: can longer clips make the state worth something?
S12_PICK=runs/campaign/default_s12/epochs/epoch_002_ema.pt
S14="$S13 --clip-length 24 --batch-sequences 3 --clips-per-epoch 90 --seed 14"
# Stage 15 (session 11): stage 14 exactly plus a temporal term in the loss (the error line's
# movement between frames, --temporal-weight 1): a job for the state that the trunk alone cannot do.
# Stage 14's folder was gone from session 11's checkout; its init, the served default, was recovered
# from models/default.onnx into S12_PICK's path (python -m model_export.recover).
S15="$S14 --temporal-weight 1"
# Stage 15b (session 11): the term trains only the ConvLSTMs (--temporal-prefix lstm.): stage 15's
# term reached the trunk, which steadied the line by reading less of the frame (re-mounts -10 points).
S15B="$S15 --temporal-prefix lstm."
# Stage 16 (session 11): stage 15 at a fifth of its weight (a later flag wins): does a smaller term
# keep stage 15's steadier line without its cost on the re-mounts?
S16="$S15 --temporal-weight 0.2"
# Stage 17 (session 12): stage 12's recipe (8 clips of 8 frames a step, 6 epochs, resets 0.05) on
# the served pick at a quarter of stage 11's peak (6.25e-6), new clips (seed 17) and a slower
# weight average (--ema 0.995, ~200 steps): a smoother path around the served weights.
S17="$S12 --lr 0.00000625 --seed 17 --ema 0.995"
# Stage 19 (session 13): stage 12's recipe on the served pick at a 512x224 input (a KITTI frame fills
# 512x155 instead of 448x135; a 16:9 frame is fitted as before), seed 19.
S19="$S12 --seed 19 --model-option input_width=512 input_height=224"
# ... and its twin (no state, so no resets): the served twin with default_s19's recipe.
S19T="$S6 --lr 0.0000125 --seed 19 --model-option input_width=512 input_height=224"
# Stage 20 (session 13): stage 17 exactly with only the driving sources of stage 5's mix, in
# its proportions (no York Urban stills, no synthetic drives).
MIX20="$K/2011_09_26_drive_0009:0.05 $O/odometry_06_image_0:0.04 \
 rotate:$K/2011_09_26_drive_0009:0.16 rotate:${K}_16x9/2011_09_26_drive_0009:0.07 \
 rotate:$O/odometry_06_image_0:0.16 rotate:${O}_16x9/odometry_06_image_0:0.07"
# Stage 22 (session 16, issue 31's fast model): stage 11's recipe (peak 2.5e-5, 180 steps, resets
# 0.05) on the served pick at a 320x96 input (a KITTI frame fills 318x96: content-shaped in effect,
# 0.27x the 448x224 FLOPs), seed 22: does the served model keep its accuracy at a third the cost?
S22="$S11 --seed 22 --model-option input_width=320 input_height=96"
stem="backbone._conv_stem backbone._bn0"
blocks() { for i in $(seq 0 "$1"); do printf ' backbone._blocks.%d.' "$i"; done; }
COMMON="--batch-sequences 2 --clip-length 8 --clips-per-epoch 160 \
 --workers 1 --threads 1 --preload --cache-mb 1500 --bn freeze-all --clip-grad 5 \
 --optimizer adamw --lr 0.0005 --weight-decay 0.01 --warmup-steps 50 --seed 3 --quiet --resume \
 --keep-epochs"
run=$1; shift
# the model: default = tchl_effnet, twin = single_effnet; stem + blocks 0-2 frozen unless _b
case $run in
  default_s10|default_s11) preset=naive_effnet init=$TWIN_S9_PICK;;
  default_s12|default_s13) preset=naive_effnet init=$S11_PICK;;
  default_s14|default_s15|default_s15b|default_s16|default_s17|default_s19|default_s20|default_s22) preset=naive_effnet init=$S12_PICK;;
  default*) preset=tchl_effnet init=runs/stage1/default.pt;;
  twin_s19) preset=single_effnet init=$TWIN_S9_PICK;;
  twin*) preset=single_effnet init=runs/stage1/single.pt;;
  *) echo "unknown run $run" >&2; exit 2;;
esac
freeze="$stem $(blocks 2)"
[ "$run" = default_b ] && freeze="$stem $(blocks 10)"
# the stage: its data, validation and settings (stage 3 from ImageNet or, _s1, from the stage-1
# weights, recovered from the ONNX file shipped before issue 15; stages 4 and 5 from stage 1)
case $run in
  default|twin|default_b) stage="--data $MIX --val $VAL";;
  *_s1) stage="--data $MIX --val $VAL --init-from $init";;
  *_s4) stage="--data $MIX4 --val $VAL4 --init-from $init $S4";;
  *_s5) stage="--data $MIX5 --val $VAL5 --init-from $init $S5";;
  *_s5b) stage="--data $MIX5 --val $VAL5 --init-from $init $S5B";;
  *_s6) stage="--data $MIX5 --val $VAL5 --init-from $init $S6";;
  *_s7) stage="--data $MIX5 --val $VAL5 --init-from $init $S7";;
  default_s8) stage="--data $MIX5 --val $VAL5 --init-from $S6_PICK $S8";;
  default_s9) stage="--data $MIX5 --val $VAL5 --init-from $S6_PICK $S9";;
  default_s10) stage="--data $MIX5 --val $VAL5 --init-from $init $S10";;
  default_s11) stage="--data $MIX5 --val $VAL5 --init-from $init $S11";;
  default_s12) stage="--data $MIX5 --val $VAL5 --init-from $init $S12";;
  default_s13) stage="--data $MIX5 --val $VAL5 --init-from $init $S13";;
  default_s14) stage="--data $MIX5 --val $VAL5 --init-from $init $S14";;
  default_s15) stage="--data $MIX5 --val $VAL5 --init-from $init $S15";;
  default_s15b) stage="--data $MIX5 --val $VAL5 --init-from $init $S15B";;
  default_s16) stage="--data $MIX5 --val $VAL5 --init-from $init $S16";;
  default_s17) stage="--data $MIX5 --val $VAL5 --init-from $init $S17";;
  default_s19) stage="--data $MIX5 --val $VAL5 --init-from $init $S19";;
  default_s22) stage="--data $MIX5 --val $VAL5 --init-from $init $S22";;
  default_s20) stage="--data $MIX20 --val $VAL5 --init-from $init $S17";;
  twin_s19) stage="--data $MIX5 --val $VAL5 --init-from $init $S19T";;
  *) echo "unknown run $run" >&2; exit 2;;
esac
# shellcheck disable=SC2086
exec .venv/bin/horizon train --preset $preset --freeze-prefix $freeze $COMMON $stage \
    --out runs/campaign/$run "$@"
