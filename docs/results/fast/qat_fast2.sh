#!/bin/bash
# Issue 31 item 2 on the session-21 fast candidate f2 (train_fast2.sh; not shipped): quantisation-
# aware int8 of its whole trunk (docs/models.md, "Quantisation-aware int8"). Written before its run:
#   1. a QAT fine-tune of runs/fast/f2/last.pt on the same data (build_fast.sh) with the default's
#      stage-12 settings as run_qat.sh uses them (peak lr 1.25e-5, resets 0.05, EMA 0.98, nothing
#      frozen), 8 clips of 4 frames a step, 6 epochs of 60 steps (360 steps), the activation
#      ranges calibrated on 16 batches before step 1; the file is the final EMA;
#   2. the QDQ export, its parity with the torch fake-quant model and lines against f2's fp32 file
#      on the validation frames (--qat-compare);
#   3. `horizon evaluate` of the default's four validation sets with f2's fp32 file as a compare
#      row, and the int8 rule: AUC within 0.5 points of fp32 on every set.
# Usage: docs/results/fast/qat_fast2.sh [extra train args]; re-run to resume.
# Session 23: SRC=f5 takes another candidate (runs/fast/$SRC/last.pt and fast.onnx) into
# runs/fast/${SRC}_qat; EXPORT_ARGS adds export options (f5: --content-shaped, its trained rule):
#   SRC=f5 EXPORT_ARGS=--content-shaped docs/results/fast/qat_fast2.sh --content-shape area 30720
set -euo pipefail
cd "$(dirname "$0")/../../.."
source docs/results/fast/fast_data.sh  # D9, FAST_DATA, FAST_PROGRESS
SRC=${SRC:-f2}
RUN=runs/fast/${SRC}_qat
VAL="data_cache/kitti/paper/2011_09_26_drive_0013 data_cache/odometry/paper/odometry_04_image_2 \
 data_cache/kitti0013_remount8_paper data_cache/odometry04_remount12_paper"
# shellcheck disable=SC2086
.venv/bin/horizon train --preset naive_effnet --init-from "runs/fast/$SRC/last.pt" --qat \
    --qat-calibration-steps 16 --data $FAST_DATA --motion-from $D9 --epochs 6 --clips-per-epoch 480 \
    --batch-sequences 8 --clip-length 4 --optimizer adamw --lr 0.0000125 --warmup-steps 13 \
    --weight-decay 0.01 --clip-grad 5 --state-reset 0.05 --ema 0.98 --seed 32 --workers 1 \
    --threads 2 --preload --cache-mb 1500 --checkpoint-minutes 5 --keep-epochs --quiet --resume \
    --val $FAST_PROGRESS \
    --out "$RUN" "$@"
# shellcheck disable=SC2086
.venv/bin/horizon export --checkpoint "$RUN/ema.pt" --out "$RUN/fast_qat.onnx" --verify \
    --qat-compare "runs/fast/$SRC/fast.onnx" --threads 2 ${EXPORT_ARGS:-} \
    --eval-frames "${VAL// /,}"
for data in $VAL; do
    .venv/bin/horizon evaluate --model "$RUN/fast_qat.onnx" --name qat_int8 \
        --compare "fp32=runs/fast/$SRC/fast.onnx" --data "$data" --out "$RUN/eval/$(basename "$data")" \
        --max-plots 0 --threads 2 --no-calibration > /dev/null
done
.venv/bin/python - "$RUN" <<'PY'
import json, pathlib, sys
worst = 0.0
for path in sorted(pathlib.Path(sys.argv[1], "eval").glob("*/metrics.json")):
    methods = json.loads(path.read_text())["methods"]
    change = 100 * (methods["model"]["auc_horizon"] - methods["compare:fp32"]["auc_horizon"])
    worst = max(worst, abs(change))
    print(f"{path.parent.name:32s} AUC int8 - fp32 {change:+.2f} points")
print(f"worst |change| {worst:.2f} points: {'qualifies' if worst <= 0.5 else 'does NOT qualify'}")
PY
