#!/bin/sh
# Walk-through-weighted fine-tuning of the bundled weights (run2 epoch 4): the training
# list holds every walk-through scene twice (230 of 515 entries, 45%), every arc once;
# the list is made by training/README.md's session-3 snippet. Re-running continues it.
exec nice -n 5 pva-train \
  --train-data /work/train_runs/data/train --train-list /work/train_runs/train_walk2.txt \
  --val-data /work/train_runs/data/val --val-samples 12 \
  -o /work/train_runs/run4 --init /work/train_runs/run2/model_000003.ckpt \
  --arch vamvsnet --views 5 --depths 192 --depth-sampling inverse \
  --size 128x96 --epochs 8 --steps-per-epoch 500 --lr 1.5e-4 --save-every 100 --log-every 50 --seed 4 --threads 1 --resume auto
