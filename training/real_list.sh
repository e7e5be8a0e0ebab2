#!/bin/sh
# The training list of training/run5.sh and run6.sh: every finished scene of the realistic
# folders (REAL, default "real": training/generate_real.sh; run6.sh adds "studio",
# training/generate_studio.sh) and of DATA/train (the bundled model's kind,
# training/generate_data.sh, so that the fine-tuning does not forget it), interleaved one
# of each in turn, as paths relative to DATA/train. A scene counts once its scene.json
# (written last) exists, so the list can be made while the generators still run.
#
#   DATA=folder [REAL="studio real"] training/real_list.sh [LIST]
#       (LIST default: $RUNS/train_real.txt, RUNS default ./runs)
#
# OLD (default all): how many DATA/train scenes to list, the first ones by seed.
# PLANES (default none): a plane count written after each realistic scene (pva-train's
# per-scene count, e.g. 32: as far apart in pixels as a real capture's at D = 192), so
# that only DATA/train's scenes train at the run's own plane counts.
set -e
DATA=${DATA:?set DATA to the training-data folder (see training/generate_data.sh)}
RUNS=${RUNS:-runs}
LIST=${1:-$RUNS/train_real.txt}
mkdir -p "$(dirname "$LIST")"
python -c "
import os, sys
data, out, old_n, subs, planes = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4].split(), sys.argv[5]
def done(sub):
    root = os.path.join(data, sub)
    return sorted(n for n in os.listdir(root) if os.path.isfile(os.path.join(root, n, 'scene.json')))
old = done('train')[:old_n] if old_n >= 0 else done('train')
suffix = ' ' + planes if planes else ''
kinds = [['../' + sub + '/' + n + suffix for n in done(sub)] for sub in subs] + [old]
mixed = [k[i] for i in range(max(map(len, kinds))) for k in kinds if i < len(k)]
open(out, 'w').write('\n'.join(mixed) + '\n')
print(out + ': ' + ' + '.join(f'{len(k)} {name}' for k, name in zip(kinds, subs + ['original'])) + ' scenes')
" "$DATA" "$LIST" "${OLD:--1}" "${REAL:-real}" "${PLANES:-}"
