#!/bin/bash
# The paper-faithful ResNet18 pair (random init, docs/results/train_resnet18.sh): export both
# (parity checked), then `horizon evaluate` on the four main sets into docs/results/resnet18/<set>/.
# Run from anywhere; ~10 min on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/../.."
mkdir -p runs/export_resnet18
for run in tchl_resnet18 single_resnet18; do
  .venv/bin/horizon export --checkpoint runs/$run/last.pt --out runs/export_resnet18/$run.onnx \
      --verify --threads "${THREADS:-1}" | grep -E "^(wrote|parity)"
done
EVAL=(.venv/bin/horizon evaluate --model runs/export_resnet18/tchl_resnet18.onnx
      --single runs/export_resnet18/single_resnet18.onnx --name tchl_resnet18
      --single-name single_resnet18 --max-plots 2 --threads "${THREADS:-1}")
"${EVAL[@]}" --data data_cache/synth_test --out docs/results/resnet18/synth_test \
    --title "ResNet18 pair: held-out synthetic test sequences"
"${EVAL[@]}" --data data_cache/kitti/paper/2011_09_26_drive_0005 --out docs/results/resnet18/kitti0005 \
    --title "ResNet18 pair: KITTI drive 0005, frames 0-49, as recorded (625x190)"
"${EVAL[@]}" --data data_cache/kitti0005_remount_paper --out docs/results/resnet18/kitti0005_remount \
    --title "ResNet18 pair: KITTI drive 0005 re-mounted (625x190)"
"${EVAL[@]}" --data data_cache/yud/test --out docs/results/resnet18/yud_test \
    --title "ResNet18 pair: York Urban test half (51 images)"
# per-frame rows: regenerate rather than commit (session 22 dropped the last three, 107 KB, for
# issue 32's 60 MB; git show 63500d6:docs/results/resnet18/kitti0005_remount/per_frame.csv)
rm -f docs/results/resnet18/*/per_frame.csv
