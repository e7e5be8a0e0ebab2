#!/bin/sh
# The bundled model's training run (see training/README.md). Re-running it continues the run (--resume auto).
exec nice -n 5 pva-train \
  --train-data /work/train_runs/data/train --val-data /work/train_runs/data/val --val-samples 30 \
  -o /work/train_runs/run1 --arch vamvsnet --views 3 --depths 96 --depth-sampling inverse \
  --size 128x96 --epochs 20 --steps-per-epoch 1000 --save-every 200 --log-every 50 --seed 0 --threads 1 --resume auto
