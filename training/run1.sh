#!/bin/sh
# Stage 1 of the bundled model's training (training/README.md, docs/training.md):
# N = 3, D = 96, 128x96 crops, 1000-step epochs.
#
#   DATA=folder training/run1.sh [RUN_DIR]
#
# DATA: the folder training/generate_data.sh wrote (DATA/train, DATA/val).
# RUN_DIR: default $RUNS/run1, with RUNS default ./runs.
# Running it again continues the run (--resume auto).
set -e
DATA=${DATA:?set DATA to the training-data folder (see training/generate_data.sh)}
RUNS=${RUNS:-runs}
OUT=${1:-$RUNS/run1}
exec nice -n 5 pva-train \
  --train-data "$DATA/train" --val-data "$DATA/val" --val-samples 30 \
  -o "$OUT" --arch vamvsnet --views 3 --depths 96 --depth-sampling inverse \
  --size 128x96 --epochs 20 --steps-per-epoch 1000 --save-every 200 --log-every 50 --seed 0 --threads 1 --resume auto
