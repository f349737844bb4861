#!/bin/bash
# Issue 30's fold campaign (protocol: docs/results/folds/README.md, written before any run).
# Usage: docs/results/folds/train_folds.sh RUN [extra horizon-train args]; re-run to resume.
#   p_WxH    date-free twin (single_effnet) from ImageNet: synthetic drives and York Urban only, so
#            it may start either fold; input W x H, letterbox.
#   fa_NAME  fold A (2011_09_30 held out), fb_NAME fold B (2011_09_26 held out): recipe NAME.
# Data: docs/results/build_data.sh, then docs/results/folds/build_folds.sh.
set -euo pipefail
cd "$(dirname "$0")/../../.."
F=data_cache/folds
stem="backbone._conv_stem backbone._bn0"
blocks() { for i in $(seq 0 "$1"); do printf ' backbone._blocks.%d.' "$i"; done; }
COMMON="--batch-sequences 2 --clip-length 8 --clips-per-epoch 160 \
 --workers 1 --threads 1 --preload --cache-mb 1500 --bn freeze-all --clip-grad 5 \
 --optimizer adamw --weight-decay 0.01 --warmup-steps 50 --seed 3 --quiet --resume \
 --keep-epochs --checkpoint-minutes 5 --freeze-prefix $stem $(blocks 2)"
DATE_FREE="data_cache/synth_train:0.4 rotate:data_cache/synth_train:0.2 \
 rotate:data_cache/yud/train:0.4"
D9=../shared/data/kitti_raw/2011_09_26/2011_09_26_drive_0009_sync
# Fold A trains on 2011_09_26, 09_28, 09_29 (every drive but 0005, report-only) and the date-free
# sources; validates on 2011_09_30 (sequence 04, the sequence 05-10 frames, both cameras) as
# recorded and re-mounted. Fold B trains on 2011_09_28, 09_29, 09_30 and the date-free sources;
# validates on drive 0013 and the 2011_09_26 stills as recorded and re-mounted.
FA_DATA="$DATE_FREE $F/a/train_video:0.15 imu:$F/a/train_video:0.2 imu:$F/a/train_stills:0.25"
FB_DATA="$DATE_FREE $F/b/train_video:0.15 imu:$F/b/train_video:0.2 imu:$F/b/train_stills:0.25"
FA_VAL="$F/a/val_video $F/a/val_video_remount $F/a/val_stills $F/a/val_stills_remount"
FB_VAL="$F/b/val_video $F/b/val_video_remount $F/b/val_stills $F/b/val_stills_remount"
# r3's recipe from ImageNet (720 steps) and r4's (the same at 1440 steps); recipes add to one
R3="--preset single_effnet --epochs 6 --clips-per-epoch 960 --batch-sequences 8 --clip-length 2 \
 --lr 0.0005 --bn freeze --motion-from $D9"
R4=${R3/--epochs 6/--epochs 12}
run=$1; shift
shape() { printf 'input_width=%s input_height=%s fit=letterbox' "${1%x*}" "${1#*x}"; }
case $run in
  p_*) size=${run#p_}
    stage="--preset single_effnet --data $DATE_FREE --val data_cache/synth_val --epochs 6 \
      --lr 0.0005 --model-option $(shape "$size")";;
  fa_*|fb_*) fold=${run:1:1} recipe=${run#f?_}
    if [ "$fold" = a ]; then data=$FA_DATA val=$FA_VAL; else data=$FB_DATA val=$FB_VAL; fi
    case $recipe in
      # r1: the date-free twin at 448x128, 6 epochs at a fine-tuning rate, OXTS motion of 0009
      r1) stage="--preset single_effnet --init-from runs/folds/p_448x128/last.pt --epochs 6 \
        --lr 0.0002 --motion-from $D9";;
      # r2: r1 at 320x96, from the date-free twin of that size
      r2) stage="--preset single_effnet --init-from runs/folds/p_320x96/last.pt --epochs 6 \
        --lr 0.0002 --motion-from $D9";;
      # r3 (session 16): from ImageNet directly on the fold mix, 320x96 letterbox, stage 1's
      # BatchNorm (--bn freeze: new layers use batch statistics; a later flag wins) and a batch of
      # 8 clips of 2 frames (16 frames of 8 mounts, so batch statistics keep what a clip's frames
      # share), peak 5e-4, 720 steps
      r3) stage="$R3 --model-option $(shape 320x96)";;
      # r3b (session 17): r3 with another seed (4), the run-to-run spread of a fold score
      r3b) stage="$R3 --model-option $(shape 320x96) --seed 4";;
      # r4 (session 17): r3 at twice the budget (12 epochs, 1440 steps), the one change
      r4) stage="$R4 --model-option $(shape 320x96)";;
      # r5 (session 17): r4 at a 448x128 letterbox (the input-size frontier)
      r5) stage="$R4 --model-option $(shape 448x128)";;
      # r6 (session 18): r4 with moment pooling (pool=moment: the mean and the column-position
      # weighted mean of the last map), the one change
      r6) stage="$R4 --model-option $(shape 320x96) pool=moment";;
      # r6b (session 18): r6 with another seed (4), as r3b was to r3
      r6b) stage="$R4 --model-option $(shape 320x96) pool=moment --seed 4";;
      # r7 (session 18): r6 with an exponential moving average of the weights (--ema 0.995, a
      # half-life of about 140 steps); the model is the final average, runs/folds/f?_r7/ema.pt
      r7) stage="$R4 --model-option $(shape 320x96) pool=moment --ema 0.995";;
      # r8 (session 18): r6 at a 448x128 letterbox (r5's input, the input-size frontier)
      r8) stage="$R4 --model-option $(shape 448x128) pool=moment";;
      # r8b (session 19): r8 with another seed (4), as r6b was to r6
      r8b) stage="$R4 --model-option $(shape 448x128) pool=moment --seed 4";;
      # r9 (session 20): r6 at twice the budget (24 epochs, 2,880 steps), the one change: the
      # budget of the fast model (docs/results/fast/train_fast.sh), on the folds
      r9) stage="${R4/--epochs 12/--epochs 24} --model-option $(shape 320x96) pool=moment";;
      # r10 (session 24): r6 with the next trunk of the family, EfficientNet-Lite1 (21 blocks
      # against 16, the same widths), its stem and first two stages frozen as r6's (blocks 0-3)
      r10) stage="$R4 --model-option $(shape 320x96) pool=moment backbone=effnet_lite1 \
        --freeze-prefix $stem $(blocks 3)";;
      # r11 (session 24): r6 with a wider fixed mount error for the imu: clips, +-12 degrees of
      # roll and pitch and 3 of yaw (the default 8 8 2; the re-mounted validation reaches 8)
      r11) stage="$R4 --model-option $(shape 320x96) pool=moment --mount-deg 12 12 3";;
      # r6dN (session 24): r6 on fold A with its stills cut to N of the 46 drives
      # (data_cache/folds/a/train_stills_N, drives_curve.sh; N=0 drops the source)
      r6d*) n=${recipe#r6d}
        [ "$fold" = a ] || { echo "r6d runs are fold A's" >&2; exit 2; }
        stills="imu:$F/a/train_stills_$n:0.25"; [ "$n" = 0 ] && stills=""
        data="${data/imu:$F\/a\/train_stills:0.25/$stills}"
        stage="$R4 --model-option $(shape 320x96) pool=moment";;
      *) echo "unknown recipe $recipe" >&2; exit 2;;
    esac
    stage="$stage --data $data --val $val";;
  *) echo "unknown run $run" >&2; exit 2;;
esac
# shellcheck disable=SC2086
exec .venv/bin/horizon train $COMMON $stage --out runs/folds/$run "$@"
