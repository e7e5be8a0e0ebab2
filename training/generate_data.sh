#!/bin/sh
# The bundled model's training data: training seeds 0-399 (object mix "train",
# 70% arc / 30% walk rigs, 10 views at 192x160), validation seeds 100000-100011 (mix
# "holdout": other proportions, counts, sizes, more floating and tilted objects; half arc,
# half walk; 10 views at 320x256). Seeds >= 100000 are reserved for validation and tests.
#
#   training/generate_data.sh DATA        (or: DATA=folder training/generate_data.sh)
#
# Writes DATA/train and DATA/val. WORKERS (default 2) sets the generator processes.
set -e
DATA=${1:-${DATA:?give the training-data folder as the first argument or set DATA}}
WORKERS=${WORKERS:-2}
python -m pvamvs.synthetic scenes "$DATA/train" --seeds 0:400 --views 10 --size 192x160 \
  --rigs arc,walk --rig-weights 0.7,0.3 --mix train --workers "$WORKERS"
python -m pvamvs.synthetic scenes "$DATA/val" --seeds 100000:100012 --views 10 --size 320x256 \
  --rigs arc,walk --mix holdout --split val --workers "$WORKERS"
