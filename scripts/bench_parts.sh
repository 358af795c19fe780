#!/usr/bin/env bash
# The model-speed table of docs/benchmarks.md: per part (dino, aggregator, camera_head, depth_head,
# point_head, backward) the time, the FLOPs counted from the shapes, GFLOP/s and % of the sgemm rate
# of the same process (`trig_bench forward --parts`), next to the official VGGT Python classes at the
# same sizes (scripts/bench_official.py), one after the other in this one run, on the same PyTorch:
#   BUILD      + the project's .venv (the PyPI torch whose LibTorch BUILD links), and, if given,
#   BUILD_113  + Debian's python3-torch 1.13 (/usr/bin/python3), the LibTorch of -DTRIG_LIBTORCH=system.
#
#   VGGT_DIR=/path/to/vggt bash scripts/bench_parts.sh build [build-1.13]
#
# VGGT_DIR is a checkout of github.com/facebookresearch/vggt (the folder holding vggt/). Cases:
#   medium forward  VGGT mode, embed 384, 8 layers, DINO depth 4, 6 views 294×518 (with the DPT's
#                   Winograd convolutions on, the default, and off);
#   tiny train step VGGT mode and TRIG mode, 6 cameras × 2 and × 4 frames at 126×224 (forward + backward
#                   of a loss on every output, DINO frozen); the official one with its aggregator
#                   recomputation (train mode, as shipped) and without.
# THREADS (default 2) intra-op threads on both sides; REPS_TINY (default 3) timed training steps.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${1:-build}
BUILD_113=${2:-}
VGGT=${VGGT_DIR:?set VGGT_DIR to a checkout of github.com/facebookresearch/vggt (the folder holding vggt/)}
THREADS=${THREADS:-2}
REPS_TINY=${REPS_TINY:-3}
MEDIUM=(--config configs/model/vggt_1b.yaml --set model.embed_dim=384 --set model.num_heads=6 --set model.depth=8
  --set model.backbone.depth=4 --set model.backbone.num_heads=6 --set "model.dpt.layers=[1,3,5,7]")
VGGT_MODE=(--set model.schedule=vggt --set model.prior.type=none "--set" "model.rig_layers=[]")

echo "# $(date -u +%Y-%m-%dT%H:%MZ) $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), threads=$THREADS"
pair() {
  local build=$1 py=$2
  local bench=("$build/tools/trig_bench" --threads "$THREADS" --log-level warn)
  local official=("$py" scripts/bench_official.py --vggt "$VGGT" --threads "$THREADS")
  echo "## build=$build python=$py torch=$("$py" -c 'import torch; print(torch.__version__)')"
  echo "### medium forward, 6 views 294x518"
  "${bench[@]}" forward "${MEDIUM[@]}" --frames 6 --cameras 1 --height 294 --width 518 --reps 1 --parts
  "${official[@]}" --preset medium --views 6 --height 294 --width 518 --reps 1
  "${bench[@]}" forward "${MEDIUM[@]}" --set model.dpt.winograd=false --frames 6 --cameras 1 --height 294 --width 518 --reps 1 --parts
  for frames in 2 4; do
    echo "### tiny training step, 6 cameras x $frames frames, 126x224"
    "${bench[@]}" forward --config configs/model/tiny.yaml "${VGGT_MODE[@]}" --frames "$frames" --cameras 6 --height 126 --width 224 \
      --reps "$REPS_TINY" --backward --parts
    "${bench[@]}" forward --config configs/model/tiny.yaml --frames "$frames" --cameras 6 --height 126 --width 224 \
      --reps "$REPS_TINY" --backward --parts
    "${official[@]}" --preset tiny --views $((6 * frames)) --height 126 --width 224 --reps "$REPS_TINY" --backward
    "${official[@]}" --preset tiny --views $((6 * frames)) --height 126 --width 224 --reps "$REPS_TINY" --backward --no-recompute
  done
}
pair "$BUILD" "${PYTHON:-.venv/bin/python}"
if [[ -n $BUILD_113 ]]; then
  pair "$BUILD_113" "${PYTHON_113:-/usr/bin/python3}"
fi
