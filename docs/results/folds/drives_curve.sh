#!/bin/bash
# Issue 30's learning curve over training drives (protocol: docs/results/folds/README.md, session
# 24's addition): r6 on fold A with its stills cut to every 2nd / every 4th of the 46 drive folders
# (name order) or dropped; then each run and r6 / r6b scored on fold A's four sets.
# Usage: docs/results/folds/drives_curve.sh [train|score]   (needs build_folds.sh's output)
# "train" builds the subsets and runs fa_r6d23 and fa_r6d12 side by side, then fa_r6d0 (each
# resumes where it stopped); "score" evaluates them into runs/folds/eval/curve/ and prints the table.
set -euo pipefail
cd "$(dirname "$0")/../../.."
F=data_cache/folds/a
subset() {  # subset N STEP: hard-linked view of every STEP-th drive folder of train_stills
  local dest=$F/train_stills_$1
  rm -rf "$dest" && mkdir -p "$dest"
  find $F/train_stills -mindepth 1 -maxdepth 1 | sort | awk -v s="$2" 'NR % s == 1' |
    while read -r d; do cp -al "$d" "$dest/"; done
  [ "$(find "$dest" -mindepth 1 -maxdepth 1 | wc -l)" = "$1" ] || { echo "subset $1" >&2; exit 1; }
}
T=docs/results/folds/train_folds.sh
case ${1:-train} in
  train)
    subset 23 2 && subset 12 4
    $T fa_r6d23 > runs/folds/fa_r6d23.log 2>&1 & a=$!
    $T fa_r6d12 > runs/folds/fa_r6d12.log 2>&1 & b=$!
    wait $a $b
    $T fa_r6d0 --threads 2 > runs/folds/fa_r6d0.log 2>&1;;
  score)
    for run in r6d0 r6d12 r6d23 r6 r6b; do
      for set in val_video val_video_remount val_stills val_stills_remount; do
        .venv/bin/horizon evaluate --model "runs/folds/fa_$run/last.pt" --name "$run" \
          --data "$F/$set" --out "runs/folds/eval/curve/$run/$set" --max-plots 0 \
          --prediction-cache runs/folds/eval/predictions --threads 2 > /dev/null
      done
    done
    .venv/bin/python - <<'PY'
import json
SETS = ("val_video", "val_video_remount", "val_stills", "val_stills_remount")
ROWS = {"raw": "model", "+ edges + motion + calibration": "model_calibrated_motion"}
print("| run (training drives) | row | " + " | ".join(SETS) + " | worst | mean |")
print("|---" * 8 + "|")
for run, drives in (("r6d0", 2), ("r6d12", 14), ("r6d23", 25), ("r6", 48), ("r6b", 48)):
    for label, key in ROWS.items():
        auc = [100 * json.load(open(f"runs/folds/eval/curve/{run}/{s}/metrics.json"))["methods"][key]["auc_horizon"] for s in SETS]
        cells = " | ".join(f"{a:.2f}" for a in auc)
        print(f"| {run} ({drives}) | {label} | {cells} | {min(auc):.2f} | {sum(auc) / 4:.2f} |")
PY
    ;;
  *) echo "usage: $0 [train|score]" >&2; exit 2;;
esac
