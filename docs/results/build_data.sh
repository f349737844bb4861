#!/bin/bash
# Builds every dataset the training campaign of issue 15 and its evaluation use, into data_cache/
# (never committed). Needs ../shared/data. Re-run safely: each build replaces its output atomically,
# synthetic sequences already rendered are kept. Split and selection rule: docs/results/campaign.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
H=".venv/bin/horizon data"
S=../shared/data
# KITTI raw drives 0005 (test), 0009 and 0013 (train): paper format and original size
$H kitti --raw $S/kitti_raw --out data_cache/kitti/paper --split all
$H kitti --raw $S/kitti_raw --out data_cache/kitti/original --split all --no-pad --scale 1
$H crop --src data_cache/kitti/original --out data_cache/kitti/original_16x9 --aspect 16:9
# KITTI odometry sequences 04 (validation) and 06 (train), another date and camera mount
$H kitti-odometry --root $S/kitti_odometry --out data_cache/odometry/paper
$H kitti-odometry --root $S/kitti_odometry --out data_cache/odometry/original --no-pad --scale 1
$H crop --src data_cache/odometry/original --out data_cache/odometry/original_16x9 --aspect 16:9
# York Urban, official split
$H yud --root $S/yud/YorkUrbanDB --out data_cache/yud/train --split train
$H yud --root $S/yud/YorkUrbanDB --out data_cache/yud/test --split test
# re-mounted sets: 6 fixed mount errors (<= +-8 deg roll and pitch) + drift each
$H rotate --src data_cache/kitti/original/2011_09_26_drive_0005 --out data_cache/kitti0005_remount \
    --mode remount --seed 11 --copies 6
$H rotate --src data_cache/kitti/paper/2011_09_26_drive_0005 --out data_cache/kitti0005_remount_paper \
    --mode remount --seed 11 --copies 6
$H crop --src data_cache/kitti0005_remount --out data_cache/kitti0005_remount_16x9 --aspect 16:9
$H rotate --src data_cache/odometry/paper/odometry_04_image_2 --out data_cache/odometry04_remount_paper \
    --mode remount --seed 4 --copies 6
# stage 4 validates on sequence 06 re-mounted too; stage 5 on drive 0013 re-mounted (2 copies)
$H rotate --src data_cache/odometry/paper/odometry_06_image_0 --out data_cache/odometry06_remount_paper \
    --mode remount --seed 6 --copies 6
$H rotate --src data_cache/kitti/paper/2011_09_26_drive_0013 --out data_cache/kitti0013_remount_paper \
    --mode remount --seed 13 --copies 2
# stage 11's wider validation re-mounts (docs/results/campaign.md): other seeds, more mounts
$H rotate --src data_cache/kitti/paper/2011_09_26_drive_0013 --out data_cache/kitti0013_remount8_paper \
    --mode remount --seed 113 --copies 8
$H rotate --src data_cache/odometry/paper/odometry_04_image_2 \
    --out data_cache/odometry04_remount12_paper --mode remount --seed 104 --copies 12
# stage 18's fresh draws of the same recipe (docs/results/campaign.md): seeds no selection has read
$H rotate --src data_cache/kitti/paper/2011_09_26_drive_0013 \
    --out data_cache/kitti0013_remount8b_paper --mode remount --seed 213 --copies 8
$H rotate --src data_cache/odometry/paper/odometry_04_image_2 \
    --out data_cache/odometry04_remount12b_paper --mode remount --seed 204 --copies 12
# moving-camera copies of the validation drives (the training trajectories): a smoother's validation
$H rotate --src data_cache/kitti/paper/2011_09_26_drive_0013 \
    --out data_cache/kitti0013_moving4_paper --mode sequence --seed 313 --copies 4
$H rotate --src data_cache/odometry/paper/odometry_04_image_2 \
    --out data_cache/odometry04_moving6_paper --mode sequence --seed 304 --copies 6
# the validation drives replaying drive 0009's recorded camera motion (its 447 OXTS packets; its
# images are training data, its motion past frame 50 is not used anywhere else)
D9=$S/kitti_raw/2011_09_26/2011_09_26_drive_0009_sync
$H rotate --src data_cache/kitti/paper/2011_09_26_drive_0013 \
    --out data_cache/kitti0013_imu4_paper --mode imu --motion-from $D9 --seed 0 --copies 4
$H rotate --src data_cache/odometry/paper/odometry_04_image_2 \
    --out data_cache/odometry04_imu8_paper --mode imu --motion-from $D9 --seed 0 --copies 8
# synthetic drives: training, validation (a few sequences) and test, disjoint seeds; textures from
# the training drives only
TEX="$S/yud/YorkUrbanDB $S/kitti_raw/2011_09_26/2011_09_26_drive_0009_sync/image_02/data"
$H synth --out data_cache/synth_train --sequences 40 --frames 48 --seed 0 --size mixed --workers 2 --textures $TEX
$H synth --out data_cache/synth_val --sequences 4 --frames 48 --seed 1 --size mixed --workers 2 --textures $TEX
$H synth --out data_cache/synth_test --sequences 8 --frames 64 --seed 2 --size mixed --workers 2 --textures $TEX
