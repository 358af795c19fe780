#!/usr/bin/env bash
# The causal fine-tune (configs/train/synthetic_causal.yaml; docs/streaming.md "Causal TRIG"):
#   bash scripts/train_causal.sh LEARN_OUT OUT       (BUILD_DIR=build by default; the build is not part of it)
# LEARN_OUT is a finished scripts/learn_synthetic.sh run: its checkpoint is the initialisation (and,
# with TRIG_CAUSAL_DISTILL=1, the teacher), and its training / validation scenes are reused (the causal
# model sees no new world). 9 minutes on 2 cores (300 steps at 1.6 s). Leaves the causal checkpoint at OUT/checkpoint and its config at OUT/config.yaml, then
# scores LEARN_OUT's held-out scenes with the causal batch forward, full prior and rig only.
# TRIG_CAUSAL_STEPS overrides train.steps; TRIG_CAUSAL_DISTILL=1 adds the distillation term against
# the init checkpoint (train.distill; it hurt here, docs/streaming.md: the recipe's teacher was trained
# on 2-timestamp clips and is weaker than the student on the causal clips of 5).
set -euo pipefail
cd "$(dirname "$0")/.."
if [[ $# -ne 2 ]]; then
  echo "usage: $0 LEARN_OUT OUT" >&2
  exit 2
fi
LEARN=$1
OUT=$2
T=${BUILD_DIR:-build}/tools
CONFIG=configs/train/synthetic_causal.yaml
STEPS=${TRIG_CAUSAL_STEPS:-}
for tool in trig_train trig_eval; do
  [[ -x $T/$tool ]] || { echo "$0: $T/$tool not built (cmake --build ${BUILD_DIR:-build} first)" >&2; exit 2; }
done
INIT=$LEARN/checkpoint/model.safetensors
for need in "$INIT" "$LEARN/scenes/train" "$LEARN/scenes/val" "$LEARN/heldout"; do
  [[ -e $need ]] || { echo "$0: $need missing: LEARN_OUT must be a finished scripts/learn_synthetic.sh run" >&2; exit 2; }
done
start=$SECONDS
mkdir -p "$OUT"
distill="train.distill.teacher=''"
[[ ${TRIG_CAUSAL_DISTILL:-0} == 1 ]] && distill="train.distill.teacher=$INIT"
echo "causal: fine-tuning $INIT ($CONFIG) -> $OUT/train"
"$T/trig_train" --threads 2 --config "$CONFIG" --output "$OUT/train" \
  --set "train.init=$INIT" --set "$distill" \
  --set "data.datasets=[{type: prepared, root: $LEARN/scenes/train}]" \
  --set "val_data.datasets=[{type: prepared, root: $LEARN/scenes/val}]" ${STEPS:+--set train.steps=$STEPS}
last=$(ls -d "$OUT"/train/checkpoints/step_* | sort | tail -n 1)
rm -rf "$OUT/checkpoint"
cp -r "$last" "$OUT/checkpoint"
cp "$OUT/train/config.yaml" "$OUT/config.yaml"
echo "causal: $(basename "$last") -> $OUT/checkpoint; scoring the held-out scenes (causal batch forward, 4-frame clips)"
for prior in full rig; do
  "$T/trig_eval" --threads 2 --log-level warn --config "$OUT/config.yaml" --checkpoint "$OUT/checkpoint" --benchmark synthetic \
    --data-root "$LEARN/heldout" --output "$OUT/eval_$prior" --prior $prior --set eval.clip_frames=4 \
    --set eval.resize.width=168 --set eval.resize.height=98 --set eval.points=depth --method "causal K=2, prior $prior"
  cat "$OUT/eval_$prior/results.md"
done
echo "causal: done in $((SECONDS - start)) s"
