#!/bin/bash
# Issue 30's folds by recording date (protocol: docs/results/folds/README.md), into
# data_cache/folds/{a,b}/ (never committed). Needs docs/results/build_data.sh's output first.
# Fold folders are hard-linked copies of built sequences (no extra space; rglob does not follow
# symlinks). Re-run safely: everything under data_cache/folds is rebuilt.
set -euo pipefail
cd "$(dirname "$0")/../../.."
H=".venv/bin/horizon data"
S=../shared/data
M=data_cache/kitti_more
# every kitti_more frame, in the paper's format like the other validation sets
$H kitti --raw $S/kitti_more/raw --out $M/paper --split present
$H kitti-odometry --root $S/kitti_more/odometry --out $M/odometry_paper
K=data_cache/kitti/paper O=data_cache/odometry/paper F=data_cache/folds
rm -rf $F && mkdir -p $F/a $F/b
view() {  # view DEST SEQUENCE_FOLDER...: DEST holds hard-linked copies of the sequences; a
  # kitti_more sequence is named more_NAME (its odometry_06_image_0 holds other frames of 06)
  local dest=$1 seq name; shift; mkdir -p "$dest"
  for seq in "$@"; do
    name=$(basename "$seq"); case $seq in $M/*) name=more_$name;; esac
    [ -e "$dest/$name" ] && { echo "view: $dest/$name twice" >&2; exit 1; }
    cp -al "$seq" "$dest/$name"
  done
}
# Fold A: 2011_09_30 held out. Train on the other dates (drive 0005 is report-only everywhere).
view $F/a/train_video $K/2011_09_26_drive_0009 $K/2011_09_26_drive_0013
view $F/a/train_stills $M/paper/2011_09_2[689]_*
view $F/a/val_video $O/odometry_04_image_2
view $F/a/val_stills $O/odometry_06_image_0 $M/odometry_paper/*  # sequences 05-10, all cameras
# Fold B: 2011_09_26 held out. Train on 2011_09_28, 09_29 and 09_30.
view $F/b/train_video $O/odometry_04_image_2 $O/odometry_06_image_0 $M/odometry_paper/*
view $F/b/train_stills $M/paper/2011_09_2[89]_*
view $F/b/val_video $K/2011_09_26_drive_0013
view $F/b/val_stills $M/paper/2011_09_26_*
# re-mounted validation: fixed mount errors (<= +-8 deg roll and pitch) plus drift; stills become
# 8-frame clips of one mount each. Seeds no selection has read.
$H rotate --src $F/a/val_video --out $F/a/val_video_remount --mode remount --seed 3004 --copies 8
$H rotate --src $F/a/val_stills --out $F/a/val_stills_remount --mode remount --seed 3005 \
    --copies 2 --length 8
$H rotate --src $F/b/val_video --out $F/b/val_video_remount --mode remount --seed 3013 --copies 4
$H rotate --src $F/b/val_stills --out $F/b/val_stills_remount --mode remount --seed 3026 \
    --copies 2 --length 8
for d in $F/?/*; do
  printf '%s: %s sequences, %s frames\n' "$d" "$(find "$d" -name labels.jsonl | wc -l)" \
    "$(find "$d" -name labels.jsonl -exec cat {} + | wc -l)"
done
