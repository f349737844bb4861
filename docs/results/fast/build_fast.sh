#!/bin/bash
# Issue 31's fast model trains on every labelled real frame except the served default's validation
# sequences (drive 0013, odometry 04) and the report-only drive 0005, so that it is scored on the
# same sets as the default. Views of built sequences into data_cache/fast/ (hard links, never
# committed). Needs docs/results/build_data.sh and docs/results/folds/build_folds.sh first.
set -euo pipefail
cd "$(dirname "$0")/../../.."
K=data_cache/kitti/paper O=data_cache/odometry/paper M=data_cache/kitti_more F=data_cache/fast
rm -rf $F && mkdir -p $F/train_video $F/train_stills
for seq in $K/2011_09_26_drive_0009 $O/odometry_06_image_0 $M/odometry_paper/*; do
  name=$(basename "$seq"); case $seq in $M/*) name=more_$name;; esac
  cp -al "$seq" "$F/train_video/$name"
done
for seq in $M/paper/2011_09_2[689]_*; do cp -al "$seq" "$F/train_stills/more_$(basename "$seq")"; done
for d in $F/*; do
  printf '%s: %s sequences, %s frames\n' "$d" "$(find "$d" -name labels.jsonl | wc -l)" \
    "$(find "$d" -name labels.jsonl -exec cat {} + | wc -l)"
done
