#!/usr/bin/env bash
# The main job on the embedded default: build TRIG and run the end-to-end pipeline that exists so far
# (today: the environment check with the measured BLAS rate). Output goes to ${TRIG_DEMO_OUT:-demo_out}.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}
OUT=${TRIG_DEMO_OUT:-demo_out}

cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build "$BUILD_DIR" -j2
mkdir -p "$OUT"
"$BUILD_DIR/tools/trig_info" | tee "$OUT/environment.txt"
echo "demo: done; results in $OUT/"
