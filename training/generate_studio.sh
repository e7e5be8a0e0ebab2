#!/bin/sh
# Studio captures for the fine-tuning of training/run6.sh, photographed with the "real"
# camera, on 80% "ring" rigs and 20% arcs; 10 views at 192x160. MIX picks the kind:
#   studio   (default) seeds 2000-2299: the plaster mix's objects on a black void in 70%
#            of the scenes, whose ground and room have no depth, so the views' depth
#            ranges span the objects alone, as a real capture's cam files do; a dark room
#            in the rest;
#   backdrop seeds 4000-4299: the same with the void as a backdrop cloth lit near the
#            subject (black to dark grey, folds, a weave), still without depth, in 85%;
#   backdrop_streaked seeds 4000-4299: the backdrop's rigs with the cloth's pile streaked
#            (greys of 3-22%).
# Held-out scenes of the same kind: seeds 100300-100311 (studio) or 100400-100411
# (backdrop, backdrop_streaked), 10 views at 320x256, rings. Seeds >= 100000 are never trained on.
#
#   training/generate_studio.sh DATA        (or: DATA=folder MIX=backdrop training/generate_studio.sh)
#
# Writes DATA/$MIX and DATA/val_$MIX. WORKERS (default 2) sets the generator processes.
set -e
DATA=${1:-${DATA:?give the training-data folder as the first argument or set DATA}}
WORKERS=${WORKERS:-2}
MIX=${MIX:-studio}
case "$MIX" in
  studio) TRAIN=2000:2300 VAL=100300:100312 ;;
  backdrop|backdrop_streaked) TRAIN=4000:4300 VAL=100400:100412 ;;
  *) echo "generate_studio.sh: MIX must be studio, backdrop or backdrop_streaked, not $MIX" >&2; exit 2 ;;
esac
python -m pvamvs.synthetic scenes "$DATA/$MIX" --seeds "$TRAIN" --views 10 --size 192x160 \
  --rigs ring,arc --rig-weights 0.8,0.2 --mix "$MIX" --camera real --workers "$WORKERS"
python -m pvamvs.synthetic scenes "$DATA/val_$MIX" --seeds "$VAL" --views 10 --size 320x256 \
  --rigs ring --mix "$MIX" --camera real --split val --workers "$WORKERS"
