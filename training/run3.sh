#!/bin/sh
# Not bundled: the stage 2 weights (run2 epoch 4) fine-tuned with the plane
# cross-entropy added to the L1 (--ce-weight). See docs/training.md for the result.
#
#   DATA=folder training/run3.sh [RUN_DIR]
#
# DATA: the training-data folder; RUN_DIR: default $RUNS/run3 (RUNS default ./runs);
# INIT: the starting weights, default $RUNS/run2/model_000003.ckpt.
# Running it again continues the run (--resume auto).
set -e
DATA=${DATA:?set DATA to the training-data folder (see training/generate_data.sh)}
RUNS=${RUNS:-runs}
OUT=${1:-$RUNS/run3}
INIT=${INIT:-$RUNS/run2/model_000003.ckpt}
exec nice -n 5 pva-train \
  --train-data "$DATA/train" --val-data "$DATA/val" --val-samples 12 \
  -o "$OUT" --init "$INIT" --ce-weight 0.1 \
  --arch vamvsnet --views 5 --depths 192 --depth-sampling inverse \
  --size 128x96 --epochs 5 --steps-per-epoch 500 --lr 1.6e-4 --save-every 100 --log-every 50 --seed 2 --threads 1 --resume auto
