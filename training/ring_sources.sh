#!/bin/sh
# Fine-tuning on sparse rings with pva-infer's source rule (docs/training.md, "Sparse
# rings and the source rule"): the data, the recovered stage 2 weights, the run. Each
# step skips what is already there, so running it again continues where it stopped.
#
#   DATA=folder RUNS=folder training/ring_sources.sh [RUN_DIR]
#
#   1. RINGS (default 120) ring scenes of 16 views at 192x160 (seeds SEED0..., default
#      6000), as many original scenes (arcs and walk-throughs, seeds 0...,
#      training/generate_data.sh's kind) and the validation scenes;
#   2. RUNS/recovered.ckpt from training/stage2.onnx (training/recover_from_onnx.py);
#   3. RUNS/train_rings.txt: each ring scene followed by an original one (training/real_list.sh);
#   4. pva-train from the recovered weights (or INIT) into RUN_DIR (default RUNS/ring_sources):
#      EPOCHS (default 8) of 300 steps, lr 1e-4 x 0.9 per epoch, N = 5, D = 192, the
#      sources chosen as pva-infer chooses them (--min-source-score 0.05).
#
# MIX (default train) is the rings' object mix; another mix's rings go to DATA/rings_MIX
# and its list to RUNS/train_rings_MIX.txt, and KEEP=1 lists stage 3's rings (DATA/rings,
# made by an earlier call with the defaults) after each of them: `MIX=photo SEED0=6200
# KEEP=1 INIT=stage3.ckpt` is stage 4's run (docs/training.md, "Photographic textures").
# WORKERS (default 2) sets the scene generator processes, THREADS (default 2) torch's.
set -e
DATA=${DATA:?set DATA to the training-data folder}
RUNS=${RUNS:-runs}
OUT=${1:-$RUNS/ring_sources}
RINGS=${RINGS:-120}
SEED0=${SEED0:-6000}
MIX=${MIX:-train}
if [ "$MIX" = train ]; then SUB=rings; LIST=$RUNS/train_rings.txt; else SUB=rings_$MIX; LIST=$RUNS/train_rings_$MIX.txt; fi
[ "${KEEP:-0}" = 1 ] && REAL="$SUB rings" || REAL=$SUB
INIT=${INIT:-$RUNS/recovered.ckpt}
EPOCHS=${EPOCHS:-8}
WORKERS=${WORKERS:-2}
THREADS=${THREADS:-2}
HERE=$(dirname "$0")

echo "== 1/4 scenes: $RINGS rings, $RINGS originals, validation"
python -m pvamvs.synthetic scenes "$DATA/$SUB" --seeds "$SEED0:$((SEED0 + RINGS))" --views 16 --size 192x160 \
  --rigs ring --mix "$MIX" --workers "$WORKERS"
python -m pvamvs.synthetic scenes "$DATA/train" --seeds "0:$RINGS" --views 10 --size 192x160 \
  --rigs arc,walk --rig-weights 0.7,0.3 --mix train --workers "$WORKERS"
python -m pvamvs.synthetic scenes "$DATA/val" --seeds 100000:100012 --views 10 --size 320x256 \
  --rigs arc,walk --mix holdout --split val --workers "$WORKERS"

echo "== 2/4 the stage 2 weights as a checkpoint"
mkdir -p "$RUNS"
[ "$INIT" != "$RUNS/recovered.ckpt" ] || [ -f "$INIT" ] || python "$HERE/recover_from_onnx.py" "$HERE/stage2.onnx" -o "$RUNS/recovered.ckpt" --check

echo "== 3/4 the training list"
DATA=$DATA REAL=$REAL OLD=$RINGS "$HERE/real_list.sh" "$LIST"

echo "== 4/4 training: $EPOCHS epochs into $OUT"
exec nice -n 5 pva-train \
  --train-data "$DATA/train" --train-list "$LIST" --val-data "$DATA/val" --val-samples 8 \
  -o "$OUT" --init "$INIT" --bn-eval --min-source-score 0.05 \
  --arch vamvsnet --views 5 --depths 192 --depth-sampling inverse \
  --size 128x96 --epochs "$EPOCHS" --steps-per-epoch 300 --lr 1e-4 --save-every 100 --log-every 50 --seed 6 --threads "$THREADS" --resume auto
