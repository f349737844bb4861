#!/bin/bash
# The validation sets of README.md here, as hard-linked views of built sequences, into
# data_cache/single_edges/ (never committed). Needs docs/results/build_data.sh's KITTI and odometry
# sets and docs/results/folds/build_folds.sh's folds first. Re-run safely: rebuilt each time.
set -euo pipefail
cd "$(dirname "$0")/../../.."
F=data_cache/folds M=data_cache/kitti_more/odometry_paper D=data_cache/single_edges
rm -rf $D && mkdir -p $D/odometry_0510 $D/odometry_0510_remount
for s in 05 07 08 09 10; do
  for c in 2 3; do
    cp -al $M/odometry_${s}_image_$c $D/odometry_0510/
    cp -al $F/a/val_stills_remount/more_odometry_${s}_image_${c}_mount0[01] $D/odometry_0510_remount/
  done
done
cp -al $F/b/val_stills $D/stills_0926
cp -al $F/b/val_stills_remount $D/stills_0926_remount
cp -al data_cache/kitti/paper/2011_09_26_drive_0013 $D/kitti0013
cp -al data_cache/odometry/paper/odometry_04_image_2 $D/odometry04
for d in $D/*; do
  printf '%s: %s frames\n' "$d" "$(find "$d" -name labels.jsonl -exec cat {} + | wc -l)"
done
