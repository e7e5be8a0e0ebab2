#!/bin/sh
# The training list of training/run4.sh: every arc scene of DATA/train once, every
# walk-through scene twice (read from each scene's scene.json "rig").
#
#   DATA=folder training/walk_list.sh [LIST]      (LIST default: $RUNS/train_walk2.txt, RUNS default ./runs)
set -e
DATA=${DATA:?set DATA to the training-data folder (see training/generate_data.sh)}
RUNS=${RUNS:-runs}
LIST=${1:-$RUNS/train_walk2.txt}
mkdir -p "$(dirname "$LIST")"
python -c "
import json, os, sys
root, out = sys.argv[1], sys.argv[2]
names = [l.strip() for l in open(os.path.join(root, 'train.txt')) if l.strip()]
walk = [s for s in names if json.load(open(os.path.join(root, s, 'scene.json')))['rig'] == 'walk']
open(out, 'w').write('\n'.join([s for s in names if s not in walk] + walk + walk) + '\n')
" "$DATA/train" "$LIST"
