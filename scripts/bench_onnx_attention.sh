#!/usr/bin/env bash
# ONNX attention at the paper's size (docs/export.md, "Attention at the paper's size"): trig_large's
# width (embed 1024, 16 heads) on T·C = 12 views (2 timestamps × 6 cameras) at 294×518, so a Rig
# layer attends over N = 12 · 782 = 9384 tokens, with two aggregator layers (both with Rig blocks),
# one backbone layer and the camera head (no DPT heads: the attention is what is measured), random
# weights. The native forward (trig_bench: LibTorch's fused SDPA), then the ONNX export with the plain
# attention (--attention-chunk 0: [1,16,N,N] scores, 5.6 GB a layer) and with query chunks (auto),
# each in ONNX Runtime on the CPU with its peak RSS, one after the other in this one run.
#
#   bash scripts/bench_onnx_attention.sh [BUILD]       THREADS (default 2), OUT (a scratch folder)
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${1:-build}
THREADS=${THREADS:-2}
OUT=${OUT:-$(mktemp -d)}
PY=${PYTHON:-.venv/bin/python}
WIDE=(--config configs/model/trig_large.yaml --set model.depth=2 "--set" "model.rig_layers=[0,1]" --set model.backbone.depth=1
  --set model.camera_head.trunk_depth=1 --set model.dpt.depth=false --set model.dpt.points=false "--set" "model.dpt.layers=[0,1,1,1]")
mkdir -p "$OUT"
echo "# $(date -u +%Y-%m-%dT%H:%MZ) $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), threads=$THREADS"
echo "## native (trig_bench forward)"
/usr/bin/time -f "native: %e s wall, %M KB peak RSS" "$BUILD/tools/trig_bench" --threads "$THREADS" --log-level warn forward \
  "${WIDE[@]}" --frames 2 --cameras 6 --height 294 --width 518 --reps 1
for chunk in 0 -1; do
  label=$([[ $chunk == 0 ]] && echo plain || echo chunked)
  echo "## export ($label attention)"
  "$BUILD/tools/trig_export" "${WIDE[@]}" --random-weights --frames 2 --cameras 6 --height 294 --width 518 --format onnx \
    --attention-chunk "$chunk" --output "$OUT/wide_$label.onnx"
  ls -l "$OUT/wide_$label.onnx"
  echo "## onnxruntime ($label attention)"
  /usr/bin/time -f "onnxruntime $label: %e s wall, %M KB peak RSS" "$PY" tests/python/run_onnx.py "$OUT/wide_$label.onnx" random \
    "$OUT/out_$label.safetensors" --threads "$THREADS"
done
"$PY" - "$OUT/out_plain.safetensors" "$OUT/out_chunked.safetensors" <<'PYEOF'
import json, struct, sys
import numpy as np
def load(path):  # the safetensors layout: u64 header length, JSON header, raw little-endian data
    raw = open(path, "rb").read()
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8:8 + n])
    types = {"F32": np.float32, "F16": np.float16, "F64": np.float64, "I64": np.int64}
    return {k: np.frombuffer(raw[8 + n + v["data_offsets"][0]:8 + n + v["data_offsets"][1]], types[v["dtype"]]).reshape(v["shape"])
            for k, v in header.items() if k != "__metadata__"}
a, b = load(sys.argv[1]), load(sys.argv[2])
for k in sorted(a):
    d = np.abs(a[k].astype(np.float64) - b[k]).max() / max(np.abs(a[k]).max(), 1e-12)
    print(f"plain vs chunked, {k}: max relative difference {d:.2e}")
PYEOF
