#!/bin/bash
# Scores selection candidates by the stage-5 rule (docs/results/campaign.md): the mean AUC over the
# five validation sets, computed as 'horizon train' validates its epochs. Writes RUN/scores_*.json.
#   docs/results/score_candidates.sh RUN CKPT...   e.g. twin_s5 runs/campaign/twin_s5/soup_5_8.pt
set -euo pipefail
cd "$(dirname "$0")/../.."
OP=data_cache/odometry/paper
VAL5="data_cache/kitti/paper/2011_09_26_drive_0013 data_cache/kitti0013_remount_paper \
 $OP/odometry_04_image_2 data_cache/odometry04_remount_paper data_cache/synth_val"
R=runs/campaign/$1
shift
# shellcheck disable=SC2086
.venv/bin/horizon validate "$@" --val $VAL5 --threads "${THREADS:-1}" \
    --json "$R/scores_$(date +%H%M%S).json"
