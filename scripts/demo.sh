#!/usr/bin/env bash
# The main job on the embedded default: build TRIG, check the environment, render a small set of
# synthetic driving scenes (6 surround cameras, exact depth, poses) in the prepared format, and read
# it back through the clip loader. Later stages (train -> eval -> export) extend this script.
# Output goes to ${TRIG_DEMO_OUT:-demo_out}.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}
OUT=${TRIG_DEMO_OUT:-demo_out}
T=$BUILD_DIR/tools

cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build "$BUILD_DIR" -j2
mkdir -p "$OUT"
"$T/trig_info" | tee "$OUT/environment.txt"
echo "demo: rendering 2 synthetic scenes (6 cameras x 8 frames at 518x294)"
"$T/trig_synth" --output "$OUT/synthetic" --scenes 2 --frames 8 --cameras 6 --width 518 --height 294 --seed 0 \
  --contact-sheet "$OUT/contact_sheet.jpg"
echo "demo: loading every 4-frame clip back (decode + resize + depth)"
"$T/trig_bench" loader --root "$OUT/synthetic" --frames 4 --workers 2
# Until trig_train lands, the model stages run on the tiny preset's initial (untrained) weights: they
# check the pipeline end to end, not the accuracy.
echo "demo: tiny model (untrained initial weights): export to TorchScript and run on a synthetic scene"
"$T/trig_convert" --init --seed 0 --config configs/model/tiny.yaml --output "$OUT/tiny_init.safetensors"
"$T/trig_export" --config configs/model/tiny.yaml --checkpoint "$OUT/tiny_init.safetensors" --frames 2 --cameras 6 \
  --height 294 --width 518 --output "$OUT/tiny.torchscript.pt" --check
"$T/trig_infer" --config configs/model/tiny.yaml --checkpoint "$OUT/tiny_init.safetensors" \
  --scene "$OUT/synthetic/synth-s0-0000" --output "$OUT/inference" --frames 2 --voxel 0.1
echo "demo: done; results in $OUT/ (synthetic/, contact_sheet.jpg, tiny.torchscript.pt, inference/, environment.txt)"
