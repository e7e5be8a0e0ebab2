#!/bin/sh
# run2's epoch-4 weights fine-tuned with the plane cross-entropy added to the L1
# (--ce-weight): the 4-plane confidence of an L1-only model at D = 192 was too low
# for fusion's conf > 0.9 (see training/README.md). Re-running continues it.
exec nice -n 5 pva-train \
  --train-data /work/train_runs/data/train --val-data /work/train_runs/data/val --val-samples 12 \
  -o /work/train_runs/run3 --init /work/train_runs/run2/model_000003.ckpt --ce-weight 0.1 \
  --arch vamvsnet --views 5 --depths 192 --depth-sampling inverse \
  --size 128x96 --epochs 5 --steps-per-epoch 500 --lr 1.6e-4 --save-every 100 --log-every 50 --seed 2 --threads 1 --resume auto
