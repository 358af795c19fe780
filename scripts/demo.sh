#!/usr/bin/env bash
# The main job on the embedded default: build TRIG, check the environment, render synthetic driving
# scenes (6 surround cameras, exact depth, poses) in the prepared format, read them back through the
# clip loader, train the tiny model on them (configs/train/synthetic_tiny.yaml, about 4 min on 2
# cores) with a PNG of its loss curve, export the trained model to TorchScript, run it on a scene, and
# score it on a held-out scene (trig_eval's metrics table: metric, no alignment). Output goes to
# ${TRIG_DEMO_OUT:-demo_out}.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}
OUT=${TRIG_DEMO_OUT:-demo_out}
T=$BUILD_DIR/tools

cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release
# Only the tools this job runs: the test binaries (the README's second command) build on their own.
cmake --build "$BUILD_DIR" -j2 --target trig_info trig_synth trig_bench trig_train_tool trig_export trig_infer_tool trig_eval_tool
mkdir -p "$OUT"
"$T/trig_info" | tee "$OUT/environment.txt"
echo "demo: rendering 2 synthetic scenes (6 cameras x 8 frames at 518x294)"
"$T/trig_synth" --output "$OUT/synthetic" --scenes 2 --frames 8 --cameras 6 --width 518 --height 294 --seed 0 \
  --contact-sheet "$OUT/contact_sheet.jpg"
echo "demo: rendering 1 validation scene (6 cameras x 4 frames, another seed)"
"$T/trig_synth" --output "$OUT/synthetic_val" --scenes 1 --frames 4 --cameras 6 --width 518 --height 294 --seed 1
echo "demo: loading every 4-frame clip back (decode + resize + depth)"
"$T/trig_bench" loader --root "$OUT/synthetic" --frames 4 --workers 2
echo "demo: training the tiny model on the synthetic scenes (150 steps; loss curve -> $OUT/train/loss_curve.png)"
"$T/trig_train" --config configs/train/synthetic_tiny.yaml --output "$OUT/train" --set "data.datasets=[{type: prepared, root: $OUT/synthetic}]" \
  --set "val_data.datasets=[{type: prepared, root: $OUT/synthetic_val}]"
CKPT=$(ls -d "$OUT"/train/checkpoints/step_* | sort | tail -n 1)
echo "demo: trained model $CKPT: export to TorchScript and run on a synthetic scene"
"$T/trig_export" --config configs/train/synthetic_tiny.yaml --checkpoint "$CKPT" --frames 2 --cameras 6 \
  --height 126 --width 224 --output "$OUT/tiny.torchscript.pt" --check
"$T/trig_infer" --config configs/train/synthetic_tiny.yaml --checkpoint "$CKPT" \
  --scene "$OUT/synthetic/synth-s0-0000" --output "$OUT/inference" --frames 2 --height 126 --width 224 --voxel 0.1
echo "demo: rendering 1 held-out scene (seed 2: neither trained nor validated on) and scoring the trained model on it"
"$T/trig_synth" --output "$OUT/heldout/synthetic" --scenes 1 --frames 4 --cameras 6 --width 518 --height 294 --seed 2
"$T/trig_eval" --config configs/train/synthetic_tiny.yaml --checkpoint "$CKPT" --benchmark synthetic --data-root "$OUT/heldout" \
  --output "$OUT/eval" --set eval.clip_frames=2 --set eval.resize.width=224 --set eval.resize.height=126 --set eval.points=depth
cat "$OUT/eval/results.md"
echo "demo: done; results in $OUT/ (synthetic/, contact_sheet.jpg, train/ with metrics.csv, loss_curve.png and checkpoints, tiny.torchscript.pt, inference/, eval/ with results.md, environment.txt)"
