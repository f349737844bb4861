#!/bin/bash
# Scores selection candidates on the validation sets of the run that saved each checkpoint (stage
# 5's five), each set's AUC and their mean computed as 'horizon train' validates its epochs (pool.py
# ranks them by the rule of docs/results/campaign.md). Writes RUN/scores_*.json, with every frame's L_e
# (--per-frame) for stage 9's paired bootstrap (docs/results/pool.py --incumbent). Score only a
# run's own checkpoints under its RUN (plot_campaign.py reads epoch_*_ema.pt names as its epochs).
#   docs/results/score_candidates.sh RUN CKPT...   e.g. twin_s5 runs/campaign/twin_s5/soup_5_8.pt
set -euo pipefail
cd "$(dirname "$0")/../.."
R=runs/campaign/$1
shift
.venv/bin/horizon validate "$@" --threads "${THREADS:-1}" --per-frame --json "$R/scores_$(date +%H%M%S).json"
