#!/bin/bash
# Scores issue 30's fold runs and the references on each fold's held-out date, as recorded and
# re-mounted (protocol: docs/results/folds/README.md), then writes docs/results/folds/summary_RECIPE.md
# (the first recipe's name) and its tables under docs/results/folds/eval_RECIPE/.
# Usage: docs/results/folds/evaluate_folds.sh RECIPE [RECIPE...]   e.g. r1 r2
# Each fold run's last checkpoint (a fixed budget: no epoch is picked) is the model; the served
# default, the served twin and the other recipes are rows beside it; the training mean comes from
# the fold's own training data. Only metrics.json and table.md are kept (per-frame rows stay in
# runs/folds/eval/).
set -euo pipefail
cd "$(dirname "$0")/../../.."
F=data_cache/folds
OUT=docs/results/folds/eval_$1
CACHE=runs/folds/eval/predictions
first=$1
# The model of a run: its final weight average (ema.pt) where the recipe keeps one (--ema, fixed
# by the recipe, not picked), else its last checkpoint.
model_of() { if [ -f "$1/ema.pt" ]; then echo "$1/ema.pt"; else echo "$1/last.pt"; fi; }
for fold in a b; do
  compare=(default=models/default.onnx)
  for recipe in "$@"; do
    [ "$recipe" = "$first" ] || compare+=("$recipe=$(model_of "runs/folds/f${fold}_$recipe")")
  done
  for set in val_video val_video_remount val_stills val_stills_remount; do
    run=runs/folds/eval/$fold/$set
    .venv/bin/horizon evaluate --model "$(model_of "runs/folds/f${fold}_$first")" --name "$first" \
      --single models/single.onnx --single-name "served twin" --compare "${compare[@]}" \
      --train-mean-from "$F/$fold/train_video" "$F/$fold/train_stills" --vp \
      --data "$F/$fold/$set" --out "$run" --title "fold $fold: $set" --max-plots 0 \
      --prediction-cache "$CACHE" --threads 2
    mkdir -p "$OUT/$fold/$set"
    cp "$run/metrics.json" "$run/table.md" "$OUT/$fold/$set/"
  done
done
.venv/bin/python docs/results/folds/folds_summary.py "$OUT" > "docs/results/folds/summary_$first.md"
cat "docs/results/folds/summary_$first.md"
