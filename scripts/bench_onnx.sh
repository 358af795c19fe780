#!/usr/bin/env bash
# The ONNX row of docs/benchmarks.md: the medium VGGT-mode forward (embed 384, 8 layers, DINO depth 4,
# 6 views at 294×518, random weights) in the native build (`trig_bench forward`) and, exported by
# `trig_export --format onnx`, in ONNX Runtime on the CPU (tests/python/run_onnx.py), one after the
# other in this one run, with the same intra-op thread count; then the export's time and file size.
#
#   bash scripts/bench_onnx.sh [BUILD]        THREADS (default 2), REPS (default 3), OUT (a scratch folder)
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${1:-build}
THREADS=${THREADS:-2}
REPS=${REPS:-3}
OUT=${OUT:-$(mktemp -d)}
PY=${PYTHON:-.venv/bin/python}
MEDIUM=(--config configs/model/vggt_1b.yaml --set model.embed_dim=384 --set model.num_heads=6 --set model.depth=8
  --set model.backbone.depth=4 --set model.backbone.num_heads=6 --set "model.dpt.layers=[1,3,5,7]"
  --set model.schedule=vggt --set model.prior.type=none "--set" "model.rig_layers=[]")
mkdir -p "$OUT"
echo "# $(date -u +%Y-%m-%dT%H:%MZ) $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), threads=$THREADS"
echo "## native (trig_bench forward), $REPS reps"
"$BUILD/tools/trig_bench" --threads "$THREADS" --log-level warn forward "${MEDIUM[@]}" --frames 6 --cameras 1 --height 294 \
  --width 518 --reps "$REPS"
for precision in fp32 fp16; do
  flag=()
  [[ $precision == fp16 ]] && flag=(--fp16)
  echo "## export ($precision)"
  /usr/bin/time -f "export: %e s wall, %M KB peak RSS" "$BUILD/tools/trig_export" "${MEDIUM[@]}" --random-weights --frames 6 \
    --cameras 1 --height 294 --width 518 --format onnx "${flag[@]}" --output "$OUT/medium_$precision.onnx" --check
  ls -l "$OUT/medium_$precision.onnx"
  echo "## onnxruntime ($precision), $REPS reps"
  "$PY" tests/python/run_onnx.py "$OUT/medium_$precision.onnx" random "$OUT/out_$precision.safetensors" --threads "$THREADS" \
    --repeat "$REPS"
done
