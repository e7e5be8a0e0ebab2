#!/bin/sh
# Stage 2 of the bundled model's training: run1's epoch-13 weights fine-tuned at the
# inference setting (N = 5, D = 192). See training/README.md, docs/training.md.
#
#   DATA=folder training/run2.sh [RUN_DIR]
#
# DATA: the training-data folder; RUN_DIR: default $RUNS/run2 (RUNS default ./runs);
# INIT: the starting weights, default $RUNS/run1/model_000012.ckpt.
# Running it again continues the run (--resume auto).
set -e
DATA=${DATA:?set DATA to the training-data folder (see training/generate_data.sh)}
RUNS=${RUNS:-runs}
OUT=${1:-$RUNS/run2}
INIT=${INIT:-$RUNS/run1/model_000012.ckpt}
exec nice -n 5 pva-train \
  --train-data "$DATA/train" --val-data "$DATA/val" --val-samples 12 \
  -o "$OUT" --init "$INIT" \
  --arch vamvsnet --views 5 --depths 192 --depth-sampling inverse \
  --size 128x96 --epochs 8 --steps-per-epoch 500 --lr 2.5e-4 --save-every 100 --log-every 50 --seed 1 --threads 1 --resume auto
