#!/bin/bash
# Evaluates the checkpoints the selection rules of docs/results/campaign.md picked (the stage-12
# default since session 10, the stage-9 twin since session 8) beside the stage-1 default and twin and
# the previously served default (PREV, stage 11's; PREV_TWIN, where the twin changed), against
# the baselines on the validation and report-only sets, then writes
# docs/results/README.md (summary.py: its tables take the compared rows from the metrics files).
# ~21 min measured in session 10 (THREADS=1 beside a training run; prediction cache warm for
# the older sets).
#   MODEL=... SINGLE=... NAME=... SINGLE_NAME=... [PREV_LABEL=stage-11 PREV=...] \
#     [PREV_TWIN_LABEL=stage-6 PREV_TWIN=... (unset or empty: no previous twin)] \
#     THREADS=2 docs/results/evaluate_campaign.sh
#   (a superseded twin: PREV_TWIN="$(.venv/bin/python docs/results/campaign_files.py stage6_single.onnx)")
set -euo pipefail
cd "$(dirname "$0")/../.."
MODEL=${MODEL:-models/default.onnx}
SINGLE=${SINGLE:-models/single.onnx}
NAME=${NAME:-naive_effnet s12}
SINGLE_NAME=${SINGLE_NAME:-single_effnet s9}
# Superseded files: models/campaign/ if still there, else runs/recovered/, else recovered from git
# commit 20d642f03c55 (campaign_files.py; it stops this script, naming what it tried, if none is).
campaign_file() { .venv/bin/python docs/results/campaign_files.py "$1"; }
STAGE1=${STAGE1:-$(campaign_file stage1_default.onnx)}
STAGE1_TWIN=${STAGE1_TWIN:-$(campaign_file stage1_single.onnx)}
PREV_LABEL=${PREV_LABEL:-stage-11}
PREV=${PREV:-$(campaign_file stage11_default.onnx)}
PREV_TWIN_LABEL=${PREV_TWIN_LABEL:-stage-6}
PREV_TWIN=${PREV_TWIN:-}
K=data_cache/kitti/original O=data_cache/odometry/original OP=data_cache/odometry/paper
# the training mean of stage 5's training data (drive 0009, sequence 06, York Urban, synthetic)
MEAN="data_cache/synth_train $K/2011_09_26_drive_0009 $O/odometry_06_image_0 data_cache/yud/train"
COMPARE=("stage-1 default=$STAGE1" "stage-1 twin=$STAGE1_TWIN" "$PREV_LABEL default=$PREV")
# PREV_TWIN= (empty) when the served twin did not change
[ -n "$PREV_TWIN" ] && COMPARE+=("$PREV_TWIN_LABEL twin=$PREV_TWIN")
EVAL=(.venv/bin/horizon evaluate --model "$MODEL" --single "$SINGLE" --name "$NAME"
      --single-name "$SINGLE_NAME" --compare "${COMPARE[@]}"
      --train-mean-from $MEAN
      --vp --prediction-cache runs/prediction_cache --max-plots 3 --threads "${THREADS:-2}")
R=${R:-docs/results}  # another folder: a dry run that fills the prediction cache
# validation (the selection rule's sets)
"${EVAL[@]}" --data data_cache/kitti/paper/2011_09_26_drive_0013 --out $R/kitti0013 \
    --title "KITTI drive 0013 as recorded (paper format, 625x190; validation)"
"${EVAL[@]}" --data data_cache/kitti0013_remount_paper --out $R/kitti0013_remount \
    --title "KITTI drive 0013 re-mounted, 2 x 144 frames (validation)"
"${EVAL[@]}" --data $OP/odometry_04_image_2 --out $R/odometry04 \
    --title "KITTI odometry 04 as recorded (another mount; validation)"
"${EVAL[@]}" --data data_cache/odometry04_remount_paper --out $R/odometry04_remount \
    --title "KITTI odometry 04 re-mounted, 6 x 51 frames (validation)"
# the wider re-mounts of the stage-11 rule (session 9 on)
"${EVAL[@]}" --data data_cache/kitti0013_remount8_paper --out $R/kitti0013_remount8 \
    --title "KITTI drive 0013 re-mounted, 8 x 144 frames, seed 113 (validation, stage 11 on)"
"${EVAL[@]}" --data data_cache/odometry04_remount12_paper --out $R/odometry04_remount12 \
    --title "KITTI odometry 04 re-mounted, 12 x 51 frames, seed 104 (validation, stage 11 on)"
"${EVAL[@]}" --data data_cache/synth_val --out $R/synth_val --title "Synthetic validation (4 x 48)"
# report only
"${EVAL[@]}" --data data_cache/kitti/paper/2011_09_26_drive_0005 --out $R/kitti0005 \
    --title "KITTI drive 0005, frames 0-49, as recorded (paper format, 625x190)"
"${EVAL[@]}" --data data_cache/kitti0005_remount_paper --out $R/kitti0005_remount \
    --title "KITTI drive 0005 re-mounted: 6 fixed mount errors up to ±8° + drift (625x190)"
"${EVAL[@]}" --data ${K}_16x9/2011_09_26_drive_0005 --out $R/kitti0005_16x9 \
    --title "KITTI drive 0005 seen by a 16:9 camera (667x375 crop)"
"${EVAL[@]}" --data data_cache/kitti0005_remount_16x9 --out $R/kitti0005_remount_16x9 \
    --title "KITTI drive 0005 re-mounted, 16:9 crop (667x375)"
"${EVAL[@]}" --data data_cache/yud/test --out $R/yud_test --title "York Urban test half (51 images, 640x480)"
"${EVAL[@]}" --data data_cache/synth_test --out $R/synth_test \
    --title "Held-out synthetic test sequences (8 x 64, 621x188 and 640x360)"
rm -f $R/synth_test/per_frame.csv  # regenerate rather than commit
if [ "$R" = docs/results ]; then .venv/bin/python $R/summary.py; fi
