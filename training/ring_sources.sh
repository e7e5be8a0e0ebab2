#!/bin/sh
# Fine-tuning on sparse rings with pva-infer's source rule (docs/training.md, "Sparse
# rings and the source rule" and "Larger renders on stage 3"): the data, the starting
# weights, the run.
# Each step skips what is already there, so running it again continues where it stopped.
#
#   DATA=folder RUNS=folder training/ring_sources.sh [RUN_DIR]
#
#   1. RINGS (default 120) ring scenes of 16 views at 192x160 (seeds SEED0..., default
#      6000; object mix MIX, default train), as many original scenes (arcs and
#      walk-throughs, seeds 0..., training/generate_data.sh's kind), HR (default 0)
#      backdrop scenes at 768x640 (seeds 4000..., photo_spacing.sh's: their planes lie as
#      far apart in pixels as a photo's) and the validation scenes;
#   2. the starting weights, recovered from an export (training/recover_from_onnx.py):
#      FROM=stage2 (the default) RUNS/recovered.ckpt from training/stage2.onnx, FROM=stage3
#      RUNS/stage3.ckpt from training/stage3.onnx; or INIT, a checkpoint of your own;
#   3. the training list RUNS/train_rings[_MIX][_hrHR].txt: in turn a backdrop scene
#      (cycling through the HR), a ring, with KEEP=1 one of stage 3's rings (DATA/rings),
#      and an original scene;
#   4. pva-train into RUN_DIR (default RUNS/ring_sources): EPOCHS (default 8) of 300
#      steps, lr 1e-4 x 0.9 per epoch, N = 5, D = 192, the sources chosen as pva-infer
#      chooses them (--min-source-score 0.05); with HR, photo_spacing.sh's confidence
#      terms (0.5 off the surface, 0.5 on it in the scenes with a void).
#
# Stage 3: the defaults, EPOCHS=3. Stage 4: FROM=stage3 HR=32 EPOCHS=3.
# Rings of another mix than train (photo: half the textures photographic, the photos
# extra) go to DATA/rings_MIX.
# WORKERS (default 2) sets the scene generator processes, THREADS (default 2) torch's.
set -e
DATA=${DATA:?set DATA to the training-data folder}
RUNS=${RUNS:-runs}
OUT=${1:-$RUNS/ring_sources}
RINGS=${RINGS:-120}
SEED0=${SEED0:-6000}
MIX=${MIX:-train}
HR=${HR:-0}
KEEP=${KEEP:-0}
FROM=${FROM:-stage2}
case "$FROM" in
  stage2) RECOVERED=$RUNS/recovered.ckpt ;;
  stage3) RECOVERED=$RUNS/stage3.ckpt ;;
  *) echo "ring_sources.sh: FROM must be stage2 or stage3, not $FROM" >&2; exit 2 ;;
esac
INIT=${INIT:-$RECOVERED}
EPOCHS=${EPOCHS:-8}
WORKERS=${WORKERS:-2}
THREADS=${THREADS:-2}
HERE=$(dirname "$0")
if [ "$MIX" = train ]; then SUB=rings; else SUB=rings_$MIX; fi
LIST=$RUNS/train_$SUB$([ "$HR" = 0 ] || echo "_hr$HR").txt
if [ "$HR" = 0 ]; then OFF_SURFACE=0 ON_SURFACE=0 ON_SCOPE=all; else OFF_SURFACE=0.5 ON_SURFACE=0.5 ON_SCOPE=void; fi

echo "== 1/4 scenes: $RINGS rings ($MIX), $RINGS originals, $HR at 768x640, validation"
python -m pvamvs.synthetic scenes "$DATA/$SUB" --seeds "$SEED0:$((SEED0 + RINGS))" --views 16 --size 192x160 \
  --rigs ring --mix "$MIX" --workers "$WORKERS"
python -m pvamvs.synthetic scenes "$DATA/train" --seeds "0:$RINGS" --views 10 --size 192x160 \
  --rigs arc,walk --rig-weights 0.7,0.3 --mix train --workers "$WORKERS"
[ "$HR" = 0 ] || python -m pvamvs.synthetic scenes "$DATA/hr_backdrop" --seeds "4000:$((4000 + HR))" --views 10 --size 768x640 \
  --rigs ring,arc --rig-weights 0.8,0.2 --mix backdrop --camera real --workers "$WORKERS"
python -m pvamvs.synthetic scenes "$DATA/val" --seeds 100000:100012 --views 10 --size 320x256 \
  --rigs arc,walk --mix holdout --split val --workers "$WORKERS"

echo "== 2/4 the starting weights"
mkdir -p "$RUNS"
[ "$INIT" != "$RECOVERED" ] || [ -f "$INIT" ] || python "$HERE/recover_from_onnx.py" "$HERE/$FROM.onnx" -o "$RECOVERED" --check

echo "== 3/4 the training list $LIST"
python3 -c "
import sys
n, hr, sub, seed0, keep = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), sys.argv[5] == '1'
rows = []
for i in range(n):
    if hr:
        rows.append(f'../hr_backdrop/scene_{4000 + i % hr:06d}')
    rows.append(f'../{sub}/scene_{seed0 + i:06d}')
    if keep:
        rows.append(f'../rings/scene_{6000 + i:06d}')
    rows.append(f'scene_{i:06d}')
open(sys.argv[6], 'w').write('\n'.join(rows) + '\n')
print(f'{sys.argv[6]}: {len(rows)} scenes')
" "$RINGS" "$HR" "$SUB" "$SEED0" "$KEEP" "$LIST"

echo "== 4/4 training: $EPOCHS epochs into $OUT"
exec nice -n 5 pva-train \
  --train-data "$DATA/train" --train-list "$LIST" --val-data "$DATA/val" --val-samples 8 \
  -o "$OUT" --init "$INIT" --bn-eval --min-source-score 0.05 \
  --off-surface-weight "$OFF_SURFACE" --on-surface-weight "$ON_SURFACE" --on-surface-scope "$ON_SCOPE" \
  --arch vamvsnet --views 5 --depths 192 --depth-sampling inverse \
  --size 128x96 --epochs "$EPOCHS" --steps-per-epoch 300 --lr 1e-4 --save-every 100 --log-every 50 --seed 6 --threads "$THREADS" --resume auto
