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
echo "demo: done; results in $OUT/ (synthetic/ scenes, contact_sheet.jpg, environment.txt)"
