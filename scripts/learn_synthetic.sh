#!/usr/bin/env bash
# The learning recipe end to end (configs/train/synthetic_learn.yaml, docs/learning.md):
#   bash scripts/learn_synthetic.sh OUT          (BUILD_DIR=build by default; the build is not part of it)
# Renders its own training scenes (trig_synth seeds 100..107), a validation scene (seed 900) and two
# held-out test scenes (seeds 2000, 2001: never seen in training), trains, leaves the final
# checkpoint at OUT/checkpoint (a training checkpoint folder, which trig_infer and trig_eval accept)
# and its config at OUT/config.yaml, then scores the held-out scenes with trig_eval at the recipe's
# resolution (168x98) and clip length (2 frames), metric, no alignment, with the points from the depth
# map and the predicted cameras (eval.points: depth; trig/infer/predict.h): that table is printed and
# kept in OUT/eval/results.md, the point head's in OUT/eval_point_head/results.md. 9–13 minutes on
# 2 cores (docs/learning.md).
set -euo pipefail
cd "$(dirname "$0")/.."
if [[ $# -ne 1 ]]; then
  echo "usage: $0 OUT" >&2
  exit 2
fi
OUT=$1
T=${BUILD_DIR:-build}/tools
CONFIG=${TRIG_LEARN_CONFIG:-configs/train/synthetic_learn.yaml}
STEPS=${TRIG_LEARN_STEPS:-}
for tool in trig_synth trig_train trig_eval; do
  [[ -x $T/$tool ]] || { echo "$0: $T/$tool not built (cmake --build ${BUILD_DIR:-build} first)" >&2; exit 2; }
done
start=$SECONDS
mkdir -p "$OUT"
echo "learn: rendering 8 training scenes (seeds 100-107), 1 validation scene (seed 900), 2 held-out scenes (seeds 2000-2001)"
"$T/trig_synth" --threads 2 --log-level warn --output "$OUT/scenes/train" --scenes 8 --first-scene 0 --frames 12 --seed 100 \
  --width 336 --height 196
"$T/trig_synth" --threads 2 --log-level warn --output "$OUT/scenes/val" --scenes 1 --frames 4 --seed 900 --width 336 --height 196
"$T/trig_synth" --threads 2 --log-level warn --output "$OUT/heldout/synthetic" --scenes 2 --frames 4 --seed 2000 \
  --width 336 --height 196
echo "learn: training ($CONFIG) -> $OUT/train"
"$T/trig_train" --threads 2 --config "$CONFIG" --output "$OUT/train" \
  --set "data.datasets=[{type: prepared, root: $OUT/scenes/train}]" \
  --set "val_data.datasets=[{type: prepared, root: $OUT/scenes/val}]" ${STEPS:+--set train.steps=$STEPS}
last=$(ls -d "$OUT"/train/checkpoints/step_* | sort | tail -n 1)
rm -rf "$OUT/checkpoint"
cp -r "$last" "$OUT/checkpoint"
cp "$OUT/train/config.yaml" "$OUT/config.yaml"
echo "learn: $(basename "$last") -> $OUT/checkpoint; scoring the held-out scenes"
for points in head depth; do
  out=$OUT/eval
  [[ $points == head ]] && out=$OUT/eval_point_head
  "$T/trig_eval" --threads 2 --log-level warn --config "$OUT/config.yaml" --checkpoint "$OUT/checkpoint" --benchmark synthetic \
    --data-root "$OUT/heldout" --output "$out" --set eval.clip_frames=2 --set eval.resize.width=168 \
    --set eval.resize.height=98 --set eval.points=$points --method "recipe, points from the $points"
done
echo "learn: the point head's Acc/Comp (eval.points: head):"
grep -A4 "^### Reconstruction" "$OUT/eval_point_head/results.md" | tail -1
cat "$OUT/eval/results.md"
echo "learn: done in $((SECONDS - start)) s (targets: Abs Rel <= 0.10, delta<1.25 >= 90 %, AUC@30 >= 95, Acc, Comp <= 1.0 m)"
