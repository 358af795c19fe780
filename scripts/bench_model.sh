#!/usr/bin/env bash
# Model benchmarks (docs/benchmarks.md): one process per case so each peak RSS is that case's own.
#   bash scripts/bench_model.sh [BUILD_DIR]        (quick cases; add FULL=1 for the trig_large forward)
set -euo pipefail
cd "$(dirname "$0")/.."
B=${1:-build}/tools/trig_bench
THREADS=${THREADS:-2}
echo "# $(date -u +%Y-%m-%dT%H:%MZ) $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
$B --threads "$THREADS" sgemm
# One layer of each kind at 6x21 and 6x40 views (D=128, 2 heads of 64, 112x196 = 8x14 patches + 5 tokens).
for views in 21 40; do
  for kind in traj rig vggt; do
    $B --threads "$THREADS" layer --kind "$kind" --frames "$views" --cameras 6 --dim 128 --heads 2 --height 112 --width 196 --reps 2
  done
done
# Full forward of the tiny preset, TRIG vs VGGT schedule, 6 cameras x 8 frames at 294x518.
$B --threads "$THREADS" forward --config configs/model/tiny.yaml --frames 8 --cameras 6 --height 294 --width 518 --reps 1
$B --threads "$THREADS" forward --config configs/model/tiny.yaml --set model.schedule=vggt --frames 8 --cameras 6 --height 294 --width 518 --reps 1
# The speed target of the shared layers: VGGT mode, embed 384, 8 layers, DINO depth 4, S = 6 at 294x518.
$B --threads "$THREADS" forward --config configs/model/vggt_1b.yaml --set model.embed_dim=384 --set model.num_heads=6 \
  --set model.depth=8 --set model.backbone.depth=4 --set model.backbone.num_heads=6 --set "model.dpt.layers=[1,3,5,7]" \
  --frames 6 --cameras 1 --height 294 --width 518 --reps 1
if [ "${FULL:-0}" = 1 ]; then
  # The paper's model at 6 cameras x 2 frames (random weights; the cost does not depend on them).
  $B --threads "$THREADS" forward --config configs/model/trig_large.yaml --frames 2 --cameras 6 --height 294 --width 518 --reps 0
fi
