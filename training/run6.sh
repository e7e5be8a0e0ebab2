#!/bin/sh
# Fine-tuning of the stage 2 weights on studio captures (training/generate_studio.sh: a
# black void behind the objects), the realistic scenes of run5.sh and the original kind,
# at the inference setting (N = 5, D = 192), with the confidence on pixels without ground
# truth (the void) as a second loss term. See training/README.md, docs/training.md.
#
#   DATA=folder training/run6.sh [RUN_DIR]
#
# DATA: the training-data folder (DATA/train, DATA/real, DATA/studio, DATA/val); RUN_DIR:
# default $RUNS/run6 (RUNS default ./runs); INIT: the starting weights, default
# $RUNS/recovered.ckpt (training/recover_from_onnx.py training/stage2.onnx); LIST:
# the training list, default $RUNS/train_studio.txt (REAL="studio real"
# training/real_list.sh LIST); OFF_SURFACE: the weight of that term, default 0.15 (0: the
# paper's L1 alone); ON_SURFACE: the weight of its counterpart on the pixels whose depth
# is right (--on-surface-weight), default 0; ON_SCOPE: where that term acts
# (--on-surface-scope all|void), default all; LR: the starting learning rate, default 2e-4;
# TRAIN_DEPTHS: plane counts drawn per step (--train-depths, e.g. 32,64,192), default 192
# only; EPOCHS: the epochs, default 12 (raise it to continue a run); STEPS: the steps of
# an epoch, default 300.
# Running it again continues the run (--resume auto).
set -e
DATA=${DATA:?set DATA to the training-data folder (see training/generate_data.sh)}
RUNS=${RUNS:-runs}
OUT=${1:-$RUNS/run6}
INIT=${INIT:-$RUNS/recovered.ckpt}
LIST=${LIST:-$RUNS/train_studio.txt}
OFF_SURFACE=${OFF_SURFACE:-0.15}
ON_SURFACE=${ON_SURFACE:-0}
ON_SCOPE=${ON_SCOPE:-all}
LR=${LR:-2e-4}
TRAIN_DEPTHS=${TRAIN_DEPTHS:-192}
EPOCHS=${EPOCHS:-12}
STEPS=${STEPS:-300}
exec nice -n 5 pva-train \
  --train-data "$DATA/train" --train-list "$LIST" --val-data "$DATA/val" --val-samples 8 \
  -o "$OUT" --init "$INIT" --bn-eval --off-surface-weight "$OFF_SURFACE" --on-surface-weight "$ON_SURFACE" --on-surface-scope "$ON_SCOPE" \
  --arch vamvsnet --views 5 --depths 192 --train-depths "$TRAIN_DEPTHS" --depth-sampling inverse \
  --size 128x96 --epochs "$EPOCHS" --steps-per-epoch "$STEPS" --lr "$LR" --save-every 100 --log-every 50 --seed 6 --threads 1 --resume auto
