#!/bin/sh
# Training data closer to real photographs (fine-tuning of training/run5.sh): training
# seeds 1000-1299 of the "plaster" mix (a few objects clustered at the centre, most of
# them weakly textured plaster, paint or matte plastic, dark backgrounds in 60% of the
# scenes), photographed with the "real" camera (stronger vignetting and defocus, wider
# exposure and white-balance changes, sensor noise, JPEG), on 55% "ring" rigs (one to
# three rings at very different elevations, some rings upside down), 30% walk-throughs
# and 15% arcs; 10 views at 192x160. Held-out scenes of the same kind, seeds
# 100200-100211 (10 views at 320x256): 100200-100205 tune (calibrate_conf.py), the
# rest are reported. Seeds >= 100000 are never trained on.
#
#   training/generate_real.sh DATA        (or: DATA=folder training/generate_real.sh)
#
# Writes DATA/real and DATA/val_real. WORKERS (default 2) sets the generator processes.
set -e
DATA=${1:-${DATA:?give the training-data folder as the first argument or set DATA}}
WORKERS=${WORKERS:-2}
python -m pvamvs.synthetic scenes "$DATA/real" --seeds 1000:1300 --views 10 --size 192x160 \
  --rigs ring,walk,arc --rig-weights 0.55,0.3,0.15 --mix plaster --camera real --workers "$WORKERS"
python -m pvamvs.synthetic scenes "$DATA/val_real" --seeds 100200:100212 --views 10 --size 320x256 \
  --rigs ring,walk --mix plaster --camera real --split val --workers "$WORKERS"
