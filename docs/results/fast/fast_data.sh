# Sourced (bash), from the repository root: the fast models' training data (build_fast.sh: every
# labelled real frame but drives 0013, 0005 and sequence 04, plus the synthetic and York Urban
# sources), the drive whose recorded motion imu: sources replay, the frozen stem and the two
# sets that only log progress. train_fast.sh, train_fast2.sh and qat_fast2.sh all read these.
# shellcheck disable=SC2034  # the sourcing script reads them
F=data_cache/fast
D9=../shared/data/kitti_raw/2011_09_26/2011_09_26_drive_0009_sync
STEM="backbone._conv_stem backbone._bn0"
FAST_DATA="data_cache/synth_train:0.4 rotate:data_cache/synth_train:0.2 \
 rotate:data_cache/yud/train:0.4 $F/train_video:0.15 imu:$F/train_video:0.2 \
 imu:$F/train_stills:0.25"
FAST_PROGRESS="data_cache/kitti/paper/2011_09_26_drive_0013 data_cache/odometry/paper/odometry_04_image_2"
