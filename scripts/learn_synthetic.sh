#!/usr/bin/env bash
# The learning recipes end to end (docs/learning.md):
#   bash scripts/learn_synthetic.sh [--long] OUT      (BUILD_DIR=build by default; the build is not part of it)
# Default, 9–13 minutes on 2 cores (1050 steps at 0.46–0.56 s): configs/train/synthetic_learn.yaml on 8 training
# scenes × 12 frames (trig_synth seed 100, scenes 0-7). --long, 40–50 minutes (5000 steps): configs/train/synthetic_learn_long.yaml
# on 64 scenes × 12 frames (seed 100, scenes 0-63). Both validate on one scene of seed 900 and are
# scored on 8 held-out scenes of seed 2000 that they never train or validate on.
# Leaves the final checkpoint at OUT/checkpoint (a training checkpoint folder, which trig_infer and
# trig_eval accept) and its config at OUT/config.yaml, then scores the held-out scenes with trig_eval
# at the recipe's resolution (168x98) and clip length (2 frames), metric, no alignment, with the points
# from the depth map and the predicted cameras (eval.points: depth; trig/infer/predict.h): that table
# is kept in OUT/eval/results.md with one row per scene in OUT/eval/scenes.csv, the mean ± sd over the
# scenes in OUT/eval/spread.md (printed), a point head's scores in OUT/eval_point_head/ (for a model that
# has one; the recipes do not), and, where .venv has numpy and Pillow, the held-out views as image |
# ground truth | prediction in OUT/depth.png.
# The same scenes with the rig only (--prior rig, the model's own ego motion) in OUT/eval_rig/.
# The lever runs of docs/learning.md change one thing through the environment:
#   TRIG_LEARN_SCENES / TRIG_LEARN_FRAMES  training scenes and frames per scene (default 8 / 12, --long 64 / 12)
#   TRIG_LEARN_SET="key=value ..."         extra trig_train --set overrides, space-separated, no spaces inside
#                                          one (e.g. data.augment.flip_probability=0.5)
#   TRIG_LEARN_EVAL_SIZE=WxH               the scoring resolution (default 168x98, the recipe's input)
#   TRIG_LEARN_STEPS, TRIG_LEARN_CONFIG    the step count, another config
#   TRIG_LEARN_HELDOUT                     held-out scenes (default 8)
set -euo pipefail
cd "$(dirname "$0")/.."
LONG=0
if [[ ${1:-} == --long ]]; then
  LONG=1
  shift
fi
if [[ $# -ne 1 ]]; then
  echo "usage: $0 [--long] OUT" >&2
  exit 2
fi
OUT=$1
T=${BUILD_DIR:-build}/tools
TRAIN_SCENES=8
CONFIG=configs/train/synthetic_learn.yaml
if [[ $LONG == 1 ]]; then
  TRAIN_SCENES=64
  CONFIG=configs/train/synthetic_learn_long.yaml
fi
CONFIG=${TRIG_LEARN_CONFIG:-$CONFIG}
TRAIN_SCENES=${TRIG_LEARN_SCENES:-$TRAIN_SCENES}
TRAIN_FRAMES=${TRIG_LEARN_FRAMES:-12}
EVAL_SIZE=${TRIG_LEARN_EVAL_SIZE:-168x98}
[[ $EVAL_SIZE =~ ^([0-9]+)x([0-9]+)$ ]] || { echo "$0: TRIG_LEARN_EVAL_SIZE must be WxH, got $EVAL_SIZE" >&2; exit 2; }
EVAL_W=${BASH_REMATCH[1]} EVAL_H=${BASH_REMATCH[2]}
EXTRA_SETS=()
for assignment in ${TRIG_LEARN_SET:-}; do EXTRA_SETS+=(--set "$assignment"); done
STEPS=${TRIG_LEARN_STEPS:-}
HELDOUT_SCENES=${TRIG_LEARN_HELDOUT:-8}
for tool in trig_synth trig_train trig_eval; do
  [[ -x $T/$tool ]] || { echo "$0: $T/$tool not built (cmake --build ${BUILD_DIR:-build} first)" >&2; exit 2; }
done
start=$SECONDS
mkdir -p "$OUT"
echo "learn: rendering $TRAIN_SCENES training scenes x $TRAIN_FRAMES frames (seed 100), 1 validation scene (seed 900), $HELDOUT_SCENES held-out scenes (seed 2000)"
"$T/trig_synth" --threads 2 --log-level warn --output "$OUT/scenes/train" --scenes "$TRAIN_SCENES" --first-scene 0 --frames "$TRAIN_FRAMES" \
  --seed 100 --width 336 --height 196
"$T/trig_synth" --threads 2 --log-level warn --output "$OUT/scenes/val" --scenes 1 --frames 4 --seed 900 --width 336 --height 196
"$T/trig_synth" --threads 2 --log-level warn --output "$OUT/heldout/synthetic" --scenes "$HELDOUT_SCENES" --frames 4 --seed 2000 \
  --width 336 --height 196
echo "learn: rendered in $((SECONDS - start)) s; training ($CONFIG) -> $OUT/train"
"$T/trig_train" --threads 2 --config "$CONFIG" --output "$OUT/train" \
  --set "data.datasets=[{type: prepared, root: $OUT/scenes/train}]" \
  --set "val_data.datasets=[{type: prepared, root: $OUT/scenes/val}]" ${STEPS:+--set train.steps=$STEPS} ${EXTRA_SETS[@]+"${EXTRA_SETS[@]}"}
last=$(ls -d "$OUT"/train/checkpoints/step_* | sort | tail -n 1)
rm -rf "$OUT/checkpoint"
cp -r "$last" "$OUT/checkpoint"
cp "$OUT/train/config.yaml" "$OUT/config.yaml"
echo "learn: $(basename "$last") -> $OUT/checkpoint after $((SECONDS - start)) s; scoring the held-out scenes"
# A model trained without the point head (model.dpt.points: false) is scored from its depth only.
POINT_SOURCES="head depth"
grep -Eq "^  dpt:.*points: false" "$OUT/config.yaml" && POINT_SOURCES=depth
for points in $POINT_SOURCES; do
  out=$OUT/eval
  extra=(--save-predictions "$OUT/predictions")
  [[ $points == head ]] && out=$OUT/eval_point_head && extra=()
  "$T/trig_eval" --threads 2 --log-level warn --config "$OUT/config.yaml" --checkpoint "$OUT/checkpoint" --benchmark synthetic \
    --data-root "$OUT/heldout" --output "$out" --set eval.clip_frames=2 --set eval.resize.width=$EVAL_W \
    --set eval.resize.height=$EVAL_H --set eval.points=$points --method "recipe, points from the $points" "${extra[@]}"
done
# The rig only (--prior rig): the calibration without the ego trajectory, so that the pose AUC is the
# model's own ego motion (the full-prior AUC above is how well it keeps the trajectory it was fed).
# Needs model.prior.traj_dropout > 0 in training to mean anything; skipped for a model without the
# decoupled prior at the rig scale.
if grep -Eq "^  prior:.*type: (entangled|none)" "$OUT/config.yaml" || ! grep -Eq "scale: rig" "$OUT/config.yaml"; then
  echo "learn: no rig-only scoring (the model has no decoupled prior at the rig scale)"
else
  "$T/trig_eval" --threads 2 --log-level warn --config "$OUT/config.yaml" --checkpoint "$OUT/checkpoint" --benchmark synthetic \
    --data-root "$OUT/heldout" --output "$OUT/eval_rig" --set eval.clip_frames=2 --set eval.resize.width=$EVAL_W \
    --set eval.resize.height=$EVAL_H --set eval.points=depth --prior rig --method "recipe, rig only"
  echo "learn: with the rig only (--prior rig: the model's own ego motion):"
  bash scripts/scene_spread.sh "$OUT/eval_rig/scenes.csv" "held-out, rig only" | tee "$OUT/eval_rig/spread.md"
fi
if [[ -f $OUT/eval_point_head/results.md ]]; then
  echo "learn: the point head's Acc/Comp (eval.points: head):"
  grep -A4 "^### Reconstruction" "$OUT/eval_point_head/results.md" | tail -1
fi
cat "$OUT/eval/results.md"
bash scripts/scene_spread.sh "$OUT/eval/scenes.csv" "held-out" | tee "$OUT/eval/spread.md"
PY=${PYTHON:-.venv/bin/python}
if [[ -x $PY ]] && "$PY" -c "import numpy, PIL" 2>/dev/null; then
  "$PY" scripts/depth_figures.py --data-root "$OUT/heldout" --pred "recipe=$OUT/predictions" --views 4 --output "$OUT/depth.png"
else
  echo "learn: depth figure skipped ($PY lacks numpy or Pillow: $PY -m pip install numpy pillow)"
fi
# The step count and seconds per step (trig_train's closing line): minutes alone do not compare
# across machines that differ 3x in speed.
steps_line=$(grep -h "time per step" "$OUT/train/train.log" | tail -n 1 | sed 's/.*time per step (\([0-9]*\) steps, \([0-9.]*\) s).*/\1 steps at \2 s a step/')
echo "learn: trained ${steps_line:-(no step timing in $OUT/train/train.log)}"
echo "learn: done in $((SECONDS - start)) s (targets: Abs Rel <= 0.10, delta<1.25 >= 90 %, AUC@30 >= 95, Acc, Comp <= 1.0 m)"
