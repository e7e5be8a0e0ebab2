#!/bin/sh
# The training list of training/run5.sh: every finished scene of DATA/real (the realistic
# kind, training/generate_real.sh) and of DATA/train (the bundled model's kind,
# training/generate_data.sh, so that the fine-tuning does not forget it), interleaved,
# as paths relative to DATA/train. A scene counts once its scene.json (written last)
# exists, so the list can be made while the generators still run.
#
#   DATA=folder training/real_list.sh [LIST]      (LIST default: $RUNS/train_real.txt, RUNS default ./runs)
#
# OLD (default all): how many DATA/train scenes to list, the first ones by seed.
set -e
DATA=${DATA:?set DATA to the training-data folder (see training/generate_data.sh)}
RUNS=${RUNS:-runs}
LIST=${1:-$RUNS/train_real.txt}
mkdir -p "$(dirname "$LIST")"
python -c "
import os, sys
data, out, old_n = sys.argv[1], sys.argv[2], int(sys.argv[3])
def done(sub):
    root = os.path.join(data, sub)
    return sorted(n for n in os.listdir(root) if os.path.isfile(os.path.join(root, n, 'scene.json')))
old = done('train')[:old_n] if old_n >= 0 else done('train')
real = ['../real/' + n for n in done('real')]
mixed = [s for pair in zip(real, old) for s in pair] + real[len(old):] + old[len(real):]
open(out, 'w').write('\n'.join(mixed) + '\n')
print(f'{out}: {len(real)} realistic + {len(old)} original scenes')
" "$DATA" "$LIST" "${OLD:--1}"
