#!/bin/sh
# Fine-tuning of the stage 2 weights on data closer to real photographs, at the inference
# setting (N = 5, D = 192). See training/README.md, docs/training.md.
#
#   DATA=folder training/run5.sh [RUN_DIR]
#
# DATA: the training-data folder (DATA/train: training/generate_data.sh, DATA/real:
# training/generate_real.sh, DATA/val); RUN_DIR: default $RUNS/run5 (RUNS default ./runs);
# INIT: the starting weights, default $RUNS/recovered.ckpt (the bundled model's weights,
# training/recover_from_onnx.py training/stage2.onnx); LIST: the training list,
# default $RUNS/train_real.txt (training/real_list.sh).
# --bn-eval: the recovered gate BatchNorm is an identity without statistics, so it
# stays in eval mode. Running it again continues the run (--resume auto).
set -e
DATA=${DATA:?set DATA to the training-data folder (see training/generate_data.sh)}
RUNS=${RUNS:-runs}
OUT=${1:-$RUNS/run5}
INIT=${INIT:-$RUNS/recovered.ckpt}
LIST=${LIST:-$RUNS/train_real.txt}
exec nice -n 5 pva-train \
  --train-data "$DATA/train" --train-list "$LIST" --val-data "$DATA/val" --val-samples 8 \
  -o "$OUT" --init "$INIT" --bn-eval \
  --arch vamvsnet --views 5 --depths 192 --depth-sampling inverse \
  --size 128x96 --epochs 12 --steps-per-epoch 300 --lr 2e-4 --save-every 100 --log-every 50 --seed 5 --threads 1 --resume auto
