#!/bin/sh
# The photo-like spacing recipe in one command (docs/training.md, "Photo-like spacing at
# D = 192"): the data, the recovered stage 2 weights, the fine-tuning, the candidate model
# and its comparison with the bundled one. Each step skips what is already there, so
# running it again continues where it stopped.
#
#   DATA=folder RUNS=folder training/photo_spacing.sh [RUN_DIR]
#
#   1. HR (default 160) backdrop scenes rendered at 768x640 (seeds 4000...; their depth
#      planes lie as far apart in pixels as a real photo's at D = 192), HR original scenes
#      at 192x160 (seeds 0..., training/generate_data.sh's kind) and its validation scenes;
#   2. RUNS/recovered.ckpt from training/stage2.onnx (training/recover_from_onnx.py);
#   3. RUNS/train_photo_spacing.txt: each 768x640 scene followed by an original one;
#   4. training/run6.sh from the recovered weights into RUN_DIR (default
#      RUNS/photo_spacing): EPOCHS (default 30) of 300 steps, LR (default 1e-4), the
#      confidence terms off and on the surface at 0.5 (on the void only), on the GPU
#      when torch has one (pva-train --device auto); STEPS sets an epoch's steps;
#   5. RUN_DIR/candidate.onnx from the last epoch (N = 5, D = 192, threshold CONF, default
#      0.5) and training/against_bundled.py on it; with TEMPLE (a Middlebury temple folder,
#      e.g. .../templeSparseRing) the temple is counted too. The exit status is
#      against_bundled.py's: 0 when the candidate passes its rule (CASES=N: only
#      the first N scenes, a rehearsal).
#
# WORKERS (default: every CPU) sets the scene generator processes. Nothing is bundled:
# training/bundle.py does that, under the same rule.
set -e
DATA=${DATA:?set DATA to the training-data folder}
RUNS=${RUNS:-runs}
OUT=${1:-$RUNS/photo_spacing}
HR=${HR:-160}
EPOCHS=${EPOCHS:-30}
CONF=${CONF:-0.5}
WORKERS=${WORKERS:-$(python3 -c 'import os; print(len(os.sched_getaffinity(0)))')}
HERE=$(dirname "$0")
TEMPLE_BOX="-0.073568 0.021728 -0.012445 0.028855 0.181892 0.062736"

echo "== 1/5 scenes: $HR at 768x640, $HR at 192x160, validation ($WORKERS workers)"
python -m pvamvs.synthetic scenes "$DATA/hr_backdrop" --seeds "4000:$((4000 + HR))" --views 10 --size 768x640 \
  --rigs ring,arc --rig-weights 0.8,0.2 --mix backdrop --camera real --workers "$WORKERS"
python -m pvamvs.synthetic scenes "$DATA/train" --seeds "0:$HR" --views 10 --size 192x160 \
  --rigs arc,walk --rig-weights 0.7,0.3 --mix train --workers "$WORKERS"
python -m pvamvs.synthetic scenes "$DATA/val" --seeds 100000:100012 --views 10 --size 320x256 \
  --rigs arc,walk --mix holdout --split val --workers "$WORKERS"

echo "== 2/5 the stage 2 weights as a checkpoint"
mkdir -p "$RUNS"
[ -f "$RUNS/recovered.ckpt" ] || python "$HERE/recover_from_onnx.py" "$HERE/stage2.onnx" -o "$RUNS/recovered.ckpt" --check

echo "== 3/5 the training list"
LIST=$RUNS/train_photo_spacing.txt
python3 -c "import sys; n = int(sys.argv[1]); print('\n'.join(v for i in range(n) for v in (f'../hr_backdrop/scene_{4000 + i:06d}', f'scene_{i:06d}')))" \
  "$HR" > "$LIST"

echo "== 4/5 training: $EPOCHS epochs into $OUT"
DATA=$DATA RUNS=$RUNS LIST=$LIST INIT=$RUNS/recovered.ckpt LR=${LR:-1e-4} OFF_SURFACE=0.5 ON_SURFACE=0.5 ON_SCOPE=void \
  EPOCHS=$EPOCHS "$HERE/run6.sh" "$OUT"

echo "== 5/5 the candidate against the bundled model"
LAST=$(ls "$OUT"/model_*.ckpt | sort | tail -1)
pva-export "$LAST" -o "$OUT/candidate.onnx" --views 5 --depths 192 --fusion-conf "$CONF" --overwrite
set -- "$OUT/candidate.onnx" ${CASES:+--cases "$CASES"}
# shellcheck disable=SC2086
[ -z "$TEMPLE" ] || set -- "$@" --temple "$TEMPLE" --bbox $TEMPLE_BOX
exec python "$HERE/against_bundled.py" "$@"
