#!/bin/bash
# Issue 31, session 22: f2's weights exported content-shaped under two rules (fast README, the
# 04:39 addition), each scored on the sets whose input the rule changes: the five 16:9 crops and
# York Urban test, into runs/fast/eval/f2c_RULE/SET/. Letterbox f2's rows are already in
# runs/fast/eval/f2/ (evaluate_fast.sh runs/fast/f2/last.pt f2).
# Usage: docs/results/fast/content_f2.sh [THREADS]   (needs runs/fast/f2/last.pt)
set -euo pipefail
cd "$(dirname "$0")/../../.."
threads=${1:-2}
SETS="kitti/original_16x9/2011_09_26_drive_0013 odometry/original_16x9/odometry_04_image_2
 kitti0013_remount8_16x9 odometry04_remount12_16x9 kitti/original_16x9/2011_09_26_drive_0005 yud/test"
for rule in "area 30720" "width 320"; do
  read -r mode target <<< "$rule"
  out=runs/fast/f2c_$mode
  [ -f "$out/fast.onnx" ] || .venv/bin/horizon export --checkpoint runs/fast/f2/last.pt \
    --out "$out/fast.onnx" --content-shaped --shape-mode "$mode" --shape-target "$target" \
    --verify --threads "$threads" > "$out.export.log"
  for set in $SETS; do
    dest=runs/fast/eval/f2c_$mode/${set//\//_}
    [ -f "$dest/metrics.json" ] || .venv/bin/horizon evaluate --model "$out/fast.onnx" \
      --data "data_cache/$set" --max-plots 0 --threads "$threads" --out "$dest" \
      --prediction-cache runs/fast/eval/predictions > /dev/null
  done
done
.venv/bin/python - "$SETS" <<'PY'
import json, sys
names = ("f2", "f2c_area", "f2c_width", "default")
print("| set | " + " | ".join(f"{m} raw / served" for m in names) + " |")
print("|---" * (len(names) + 1) + "|")
for s in sys.argv[1].split():
    cells = []
    for m in names:
        d = json.load(open(f"runs/fast/eval/{m}/{s.replace('/', '_')}/metrics.json"))["methods"]
        served = d.get("model_calibrated_motion")
        cells.append(f"{100 * d['model']['auc_horizon']:.2f} / "
                     + (f"{100 * served['auc_horizon']:.2f}" if served else "—"))
    print(f"| {s} | " + " | ".join(cells) + " |")
PY
