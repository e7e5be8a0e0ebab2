#!/bin/sh
# Not bundled: the stage 2 weights (run2 epoch 4) fine-tuned with walk-throughs weighted
# up: the training list holds every walk-through scene twice (230 of 515 entries, 45%),
# every arc once (make it with training/walk_list.sh). See docs/training.md.
#
#   DATA=folder training/run4.sh [RUN_DIR]
#
# DATA: the training-data folder; RUN_DIR: default $RUNS/run4 (RUNS default ./runs);
# INIT: the starting weights, default $RUNS/run2/model_000003.ckpt;
# LIST: the weighted list, default $RUNS/train_walk2.txt.
# Running it again continues the run (--resume auto).
set -e
DATA=${DATA:?set DATA to the training-data folder (see training/generate_data.sh)}
RUNS=${RUNS:-runs}
OUT=${1:-$RUNS/run4}
INIT=${INIT:-$RUNS/run2/model_000003.ckpt}
LIST=${LIST:-$RUNS/train_walk2.txt}
exec nice -n 5 pva-train \
  --train-data "$DATA/train" --train-list "$LIST" \
  --val-data "$DATA/val" --val-samples 12 \
  -o "$OUT" --init "$INIT" \
  --arch vamvsnet --views 5 --depths 192 --depth-sampling inverse \
  --size 128x96 --epochs 8 --steps-per-epoch 500 --lr 1.5e-4 --save-every 100 --log-every 50 --seed 4 --threads 1 --resume auto
