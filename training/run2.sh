#!/bin/sh
# Fine-tuning of run1's epoch-13 weights at the inference setting (N = 5, D = 192):
# the bundled model's second stage (see training/README.md). Re-running continues it.
exec nice -n 5 pva-train \
  --train-data /work/train_runs/data/train --val-data /work/train_runs/data/val --val-samples 12 \
  -o /work/train_runs/run2 --init /work/train_runs/run1/model_000012.ckpt \
  --arch vamvsnet --views 5 --depths 192 --depth-sampling inverse \
  --size 128x96 --epochs 8 --steps-per-epoch 500 --lr 2.5e-4 --save-every 100 --log-every 50 --seed 1 --threads 1 --resume auto
