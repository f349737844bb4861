# Sourced (bash), from the repository root: campaign stage 5's split, which stages 5-23 train and
# validate on (docs/results/campaign.md). Train: drive 0009 (2011_09_26) and sequence 06
# (2011_09_30); validate: drive 0013 and sequence 04, as recorded and re-mounted, plus synth_val.
# shellcheck disable=SC2034  # the sourcing script reads them
K=data_cache/kitti/original O=data_cache/odometry/original OP=data_cache/odometry/paper
MIX5="data_cache/synth_train:0.15 $K/2011_09_26_drive_0009:0.05 $O/odometry_06_image_0:0.04 \
 rotate:$K/2011_09_26_drive_0009:0.16 rotate:${K}_16x9/2011_09_26_drive_0009:0.07 \
 rotate:$O/odometry_06_image_0:0.16 rotate:${O}_16x9/odometry_06_image_0:0.07 \
 rotate:data_cache/yud/train:0.30"
VAL5="data_cache/kitti/paper/2011_09_26_drive_0013 data_cache/kitti0013_remount_paper \
 $OP/odometry_04_image_2 data_cache/odometry04_remount_paper data_cache/synth_val"
