#!/usr/bin/env bash
# LibTorch 2.x vs 1.13 side by side, in one run on one machine (docs/benchmarks.md):
#   bash scripts/bench_libtorch.sh [BUILD_2X] [BUILD_113]      (defaults: build, build-1.13)
# Cases alternate between the two builds so that drift of the machine hits both alike:
#   - the medium VGGT-mode forward: embed 384, 8 layers, DINO depth 4, 6 views at 294x518
#   - a `tiny` training step (forward + backward) at 6 cameras x 2 and x 4 frames, 126x224
#   - peak memory of one global-attention (VGGT) layer at 6x21 and 6x40 views (D 128, 112x196)
set -euo pipefail
cd "$(dirname "$0")/.."
NEW=${1:-build}/tools/trig_bench
OLD=${2:-build-1.13}/tools/trig_bench
THREADS=${THREADS:-2}
echo "# $(date -u +%Y-%m-%dT%H:%MZ) $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $THREADS threads"
for b in "$NEW" "$OLD"; do
  echo "# $b: $(${b%trig_bench}trig_info --no-blas-check | sed -n 2p)"
  $b --threads "$THREADS" sgemm
done
medium=(--config configs/model/vggt_1b.yaml --set model.embed_dim=384 --set model.num_heads=6 --set model.depth=8
  --set model.backbone.depth=4 --set model.backbone.num_heads=6 --set "model.dpt.layers=[1,3,5,7]"
  --frames 6 --cameras 1 --height 294 --width 518 --reps 1)
for b in "$NEW" "$OLD"; do $b --threads "$THREADS" forward "${medium[@]}"; done
for t in 2 4; do
  for b in "$NEW" "$OLD"; do
    $b --threads "$THREADS" forward --config configs/model/tiny.yaml --backward --frames "$t" --cameras 6 \
      --height 126 --width 224 --reps 2
  done
done
for views in 21 40; do
  for b in "$NEW" "$OLD"; do
    $b --threads "$THREADS" layer --kind vggt --frames "$views" --cameras 6 --dim 128 --heads 2 --height 112 --width 196 --reps 1
  done
done
