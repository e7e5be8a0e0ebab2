#!/bin/sh
# Studio captures for the fine-tuning of training/run6.sh: training seeds 2000-2299 of the
# "studio" mix (the plaster mix's objects on a black void in 70% of the scenes, whose
# ground and room have no depth, so the views' depth ranges span the objects alone, as a
# real capture's cam files do; a dark room in the rest), photographed with the "real"
# camera, on 80% "ring" rigs and 20% arcs; 10 views at 192x160. Held-out scenes of the
# same kind, seeds 100300-100311 (10 views at 320x256, rings). Seeds >= 100000 are never
# trained on.
#
#   training/generate_studio.sh DATA        (or: DATA=folder training/generate_studio.sh)
#
# Writes DATA/studio and DATA/val_studio. WORKERS (default 2) sets the generator processes.
set -e
DATA=${1:-${DATA:?give the training-data folder as the first argument or set DATA}}
WORKERS=${WORKERS:-2}
python -m pvamvs.synthetic scenes "$DATA/studio" --seeds 2000:2300 --views 10 --size 192x160 \
  --rigs ring,arc --rig-weights 0.8,0.2 --mix studio --camera real --workers "$WORKERS"
python -m pvamvs.synthetic scenes "$DATA/val_studio" --seeds 100300:100312 --views 10 --size 320x256 \
  --rigs ring --mix studio --camera real --split val --workers "$WORKERS"
