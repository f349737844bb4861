#!/bin/bash
# Issue 31 item 2: quantisation-aware int8 of the served default (docs/models.md, "Quantisation-aware
# int8"). Written before its run; session 16 ran it shortened (90 steps of 2 clips, campaign stage
# 23 in docs/results/campaign.md). Re-run with the same arguments to resume (--resume).
#   1. the served weights, recovered from models/default.onnx;
#   2. a QAT fine-tune on the stage-5 mix with stage 12's recipe (docs/results/train_campaign.sh,
#      default_s12: 8 clips of 8 frames a step, 6 epochs of 30 steps = 180 steps, peak lr 1.25e-5,
#      resets 0.05, EMA 0.98), nothing frozen (int8 loses the horizon in the early layers, so they
#      must adapt), the activation ranges calibrated on 16 batches (1,024 frames) before step 1;
#   3. the QDQ export (whole trunk int8), its parity with torch, int8 kernels and speed vs fp32;
#   4. `horizon evaluate` on the five validation sets with the fp32 default as a compare row, and
#      the qualification rule of the int8 copies: AUC within 0.5 points of fp32 on every set.
# About 30-60 min of training on 2 cores, 20 min of evaluation. Usage: run_qat.sh [extra train args]
set -euo pipefail
cd "$(dirname "$0")/../../.."
source docs/results/stage5_sets.sh  # K, O, OP, MIX5, VAL5
RUN=runs/qat/default_qat
INIT=runs/qat/default_recovered.pt
[ -f "$INIT" ] || .venv/bin/python -m model_export.recover models/default.onnx --out "$INIT"
# shellcheck disable=SC2086
.venv/bin/horizon train --preset naive_effnet --init-from "$INIT" --qat --qat-calibration-steps 16 \
    --data $MIX5 --val $VAL5 --epochs 6 --clips-per-epoch 240 --batch-sequences 8 --clip-length 8 \
    --optimizer adamw --lr 0.0000125 --warmup-steps 13 --weight-decay 0.01 --clip-grad 5 \
    --state-reset 0.05 --ema 0.98 --seed 31 --workers 1 --threads 2 --preload --cache-mb 1500 \
    --checkpoint-minutes 5 --keep-epochs --quiet --resume --out "$RUN" "$@"
# The export: QDQ file, parity with the torch fake-quant model, the int8 kernel count, and lines
# and speed against the served fp32 file on the labelled validation frames.
.venv/bin/horizon export --checkpoint "$RUN/ema.pt" --out runs/qat/default_qat.onnx --verify \
    --qat-compare models/default.onnx --threads 2 \
    --eval-frames "data_cache/kitti/paper/2011_09_26_drive_0013,data_cache/kitti0013_remount_paper,$OP/odometry_04_image_2,data_cache/odometry04_remount_paper"
for data in $VAL5; do
    name=$(basename "$data")
    .venv/bin/horizon evaluate --model runs/qat/default_qat.onnx --name qat_int8 \
        --compare fp32=models/default.onnx --data "$data" --out "runs/qat/eval/$name" \
        --max-plots 0 --threads 2
done
# The rule (as for the post-training int8 copies): AUC within 0.5 points of fp32 on every set.
.venv/bin/python - <<'PY'
import json, pathlib
worst = 0.0
for path in sorted(pathlib.Path("runs/qat/eval").glob("*/metrics.json")):
    methods = json.loads(path.read_text())["methods"]
    change = 100 * (methods["model"]["auc_horizon"] - methods["compare:fp32"]["auc_horizon"])
    worst = max(worst, abs(change))
    print(f"{path.parent.name:32s} AUC int8 - fp32 {change:+.2f} points")
print(f"worst |change| {worst:.2f} points: {'qualifies' if worst <= 0.5 else 'does NOT qualify'}")
PY
