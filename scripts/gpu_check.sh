#!/usr/bin/env bash
# The CUDA checks of TRIG, for a machine with a GPU and Python's torch of the pinned version
# (scripts/torch_version.txt) but none of the Debian -dev packages the build needs, and no network.
#
#   bash scripts/gpu_check.sh bundle [DIR]        here: the tools built against .venv's LibTorch, the
#                                                 shared libraries they need beyond LibTorch / CUDA /
#                                                 glibc, and the golden data -> DIR (default gpu_bundle)
#   bash scripts/gpu_check.sh run [DIR|DIR.tar.xz] [REPORT]
#                                                 there: every check in one go -> REPORT (Markdown,
#                                                 default $OUT/gpu_report.md or DIR/gpu_report.md)
# On the lent machine (device tool): carry gpu_bundle.tar.xz and run
#   bash scripts/gpu_check.sh run gpu_bundle.tar.xz "$OUT/gpu_report.md"
#
# `run` uses LibTorch from the Python torch it finds (TRIG_GPU_PYTHON, default python3), so the torch
# there must be the version the bundle was built against. TRIG_GPU_CHECK_DEVICE=cpu runs the same
# steps on the CPU with small sizes: the dry run that checks the script itself on a machine without a
# GPU. Checks, in order:
#   1. trig_info: LibTorch version, CUDA build, visible GPUs, attention kernel
#   2. golden parity (official VGGT outputs, ../shared/golden/vggt_small) in float32 and under bf16 autocast
#   3. a `tiny` training step under bf16 autocast and its loss against the same step in float32 on the CPU
#   4. the NCCL header version equals the loaded libnccl's (trig_info), and a one-rank NCCL all-reduce
#      through the project's communicator (trig_bench allreduce)
#   5. CUDA TorchScript export, reload and comparison (trig_export --check), then torch.jit.load in Python
#   6. trig_large forward time at 6x2 and 6x21 views, SDPA vs the chunked kernel
#   7. the chunked stream (trig_infer --stream, bf16) of trig_large over a 6-camera drive of 64
#      timestamps at 518x294: timestamps/s, p50 / p95 latency per timestamp, peak allocated memory
#   8. the causal stream (--stream-mode causal, bf16) of trig_large over the same drive, K = 8 and 16:
#      the same figures and the cache size
#   9. ONNX: the golden configuration exported (trig_export --format onnx --check) and, where the
#      Python has onnxruntime-gpu, run by its CUDA execution provider against the golden outputs; the
#      medium VGGT-mode forward in fp32 and fp16, timed
#  10. the long learning recipe trained on the GPU (bf16) for TRIG_GPU_TRAIN_SECONDS (240) and scored on
#      8 held-out scenes of 4 seeds: steps/s and the held-out table
set -uo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
MODE="${1:-}"
BUNDLE="${2:-gpu_bundle}"

bundle() {
  local build="${BUILD_DIR:-$ROOT/build}"
  local golden="${TRIG_SHARED_DIR:-$ROOT/../shared}/golden/vggt_small"
  local tools=(trig_info trig_infer trig_train trig_eval trig_export trig_bench trig_synth trig_convert)
  for t in "${tools[@]}"; do
    [ -x "$build/tools/$t" ] || { echo "gpu_check: $build/tools/$t is missing: build first" >&2; exit 1; }
  done
  [ -f "$golden/weights.safetensors" ] || { echo "gpu_check: no golden data in $golden" >&2; exit 1; }
  rm -rf "$BUNDLE"
  mkdir -p "$BUNDLE/bin" "$BUNDLE/lib" "$BUNDLE/golden"
  for t in "${tools[@]}"; do cp "$build/tools/$t" "$BUNDLE/bin/"; done
  strip "$BUNDLE"/bin/* 2>/dev/null || true
  # Debian's OpenCV image codecs pull in GDAL and GDCM (GIS and DICOM formats) and through them about
  # a hundred libraries, 200 MB: more than may travel to the GPU machine. The project reads JPEG and
  # PNG only, so the bundle gets stand-ins for those libraries that define just the functions
  # libopencv_imgcodecs links to (each returns 0; none is called for JPEG or PNG).
  local codecs stubs="$BUNDLE/lib"
  codecs="$(ldd "$BUNDLE/bin/trig_train" | awk '/libopencv_imgcodecs/ {print $3}')"
  if [ -n "$codecs" ] && command -v gcc > /dev/null; then
    nm -D --undefined-only "$codecs" | awk '{print $2}' | sed 's/@.*//' | sort -u > "$BUNDLE/undefined.txt"
    for lib in $(ldd "$codecs" | awk '/libgdal|libgdcm/ {print $3}'); do
      local soname
      soname="$(basename "$lib")"
      nm -D --defined-only "$lib" | awk '$2 == "T" {print $3}' | sed 's/@.*//' | sort -u |
        comm -12 - "$BUNDLE/undefined.txt" |
        awk '{printf "long stub_%d(void) __asm__(\"%s\");\nlong stub_%d(void) { return 0; }\n", NR, $1, NR}' > "$BUNDLE/stub.c"
      gcc -shared -fPIC -Wl,-soname,"$soname" -o "$stubs/$soname" "$BUNDLE/stub.c"
    done
    rm -f "$BUNDLE/stub.c" "$BUNDLE/undefined.txt"
  fi
  # Shared libraries outside LibTorch's wheel, the CUDA libraries, the C / C++ runtime and the
  # stand-ins above (resolved with the stand-ins in place, so GDAL's own dependencies drop out).
  LD_LIBRARY_PATH="$stubs" ldd "$BUNDLE"/bin/* | awk '/=> \// {print $3}' | sort -u | while read -r lib; do
    case "$lib" in "$stubs"/*) continue ;; esac
    case "$lib" in
      */site-packages/*|*/cuda*/*|*/libc.so*|*/libm.so*|*/libdl.so*|*/libpthread.so*|*/librt.so*|*/ld-linux*|\
      */libstdc++.so*|*/libgcc_s.so*|*/libcuda.so*) ;;
      *) cp -L "$lib" "$BUNDLE/lib/" ;;
    esac
  done
  strip --strip-unneeded "$BUNDLE"/lib/* 2>/dev/null || true
  cp "$golden"/{weights.safetensors,inputs.safetensors,outputs.safetensors} "$BUNDLE/golden/"
  cp "$ROOT/scripts/torch_version.txt" "$BUNDLE/"
  # What travels to the GPU machine: one archive (at most 64 MiB may go with a command there).
  tar -C "$(dirname "$BUNDLE")" -cf - "$(basename "$BUNDLE")" | xz -T2 -6 > "$BUNDLE.tar.xz"
  echo "gpu_check: bundle $BUNDLE: $(du -sh "$BUNDLE" | cut -f1) ($(ls "$BUNDLE/lib" | wc -l) libraries)," \
       "archive $BUNDLE.tar.xz: $(du -sh "$BUNDLE.tar.xz" | cut -f1)"
}

run_checks() {
  if [ -f "$BUNDLE" ] && [[ "$BUNDLE" == *.tar.xz ]]; then  # the archive `bundle` wrote
    local unpacked
    unpacked="$(mktemp -d)"
    tar -C "$unpacked" -xJf "$BUNDLE"
    BUNDLE="$(ls -d "$unpacked"/*/ | head -n1)"
    BUNDLE="${BUNDLE%/}"
  fi
  local py="${TRIG_GPU_PYTHON:-python3}"
  local dev="${TRIG_GPU_CHECK_DEVICE:-cuda}"
  local bin="$BUNDLE/bin" work
  local report="${3:-${OUT:-$BUNDLE}/gpu_report.md}"
  work="$(mktemp -d)"
  local torch_lib
  torch_lib="$("$py" -c 'import os, torch; print(os.path.join(os.path.dirname(torch.__file__), "lib"))')" || {
    echo "gpu_check: $py has no torch" >&2; exit 1; }
  export LD_LIBRARY_PATH="$BUNDLE/lib:$torch_lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
  local failures=0
  : > "$report"
  say() { echo "$*" | tee -a "$report"; }
  step() {  # step NAME SECONDS CMD...: runs CMD with a time limit, its output into the report
    local name="$1" limit="$2"; shift 2
    say ""; say "### $name"; say '```'
    local t0=$SECONDS
    timeout "$limit" "$@" > "$work/step.log" 2>&1
    local rc=$?
    tail -n 25 "$work/step.log" | tee -a "$report"
    say '```'
    say "exit $rc, $((SECONDS - t0)) s"
    [ "$rc" -eq 0 ] || failures=$((failures + 1))
    return "$rc"
  }
  say "# TRIG GPU check"
  say ""
  say "date $(date -u +%FT%TZ), host $(hostname), device $dev, torch $("$py" -c 'import torch; print(torch.__version__)')," \
      "bundle built for torch $(cat "$BUNDLE/torch_version.txt")"
  if [ "$dev" = cuda ]; then say "$(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>&1 | head -n1)"; fi

  step "1. trig_info" 120 "$bin/trig_info" --no-blas-check --device "$dev"

  local gcfg="$ROOT/configs/model/vggt_small_golden.yaml" g="$BUNDLE/golden"
  step "2a. golden parity, float32" 300 bash -c "'$bin/trig_infer' --config '$gcfg' --weights '$g/weights.safetensors' \
    --tensors '$g/inputs.safetensors' --output '$work/parity_fp32.safetensors' --device $dev && \
    '$py' '$ROOT/scripts/compare_outputs.py' '$g/outputs.safetensors' '$work/parity_fp32.safetensors' 1e-4"
  if [ "$dev" = cuda ]; then
    # bf16 autocast: the error is reported; 5e-2 relative is the bound for a bf16 forward of this depth.
    step "2b. golden parity, bf16 autocast" 300 bash -c "'$bin/trig_infer' --config '$gcfg' --weights '$g/weights.safetensors' \
      --tensors '$g/inputs.safetensors' --output '$work/parity_bf16.safetensors' --device cuda --bf16 && \
      '$py' '$ROOT/scripts/compare_outputs.py' '$g/outputs.safetensors' '$work/parity_bf16.safetensors' 5e-2"
  fi

  # 3. One training step of `tiny` on a synthetic scene, on the CPU in float32 and on $dev (bf16 on CUDA).
  "$bin/trig_synth" --output "$work/synth" --scenes 1 --frames 4 --cameras 6 --width 224 --height 126 --seed 0 \
    > "$work/synth.log" 2>&1 || { say "trig_synth failed: $(tail -n 3 "$work/synth.log")"; failures=$((failures + 1)); }
  local train_args=(--config "$ROOT/configs/train/synthetic_tiny.yaml" --no-progress
    --set "data.datasets=[{type: prepared, root: $work/synth}]" --set "val_data.datasets=[{type: prepared, root: $work/synth}]"
    --set train.steps=2 --set train.val_every=0 --set train.checkpoint_every=2 --set train.log_every=1)
  step "3a. tiny training step, CPU float32" 300 "$bin/trig_train" "${train_args[@]}" --output "$work/train_cpu" --device cpu
  step "3b. tiny training step, $dev (bf16 autocast on CUDA)" 300 "$bin/trig_train" "${train_args[@]}" --set train.bf16=true \
    --output "$work/train_dev" --device "$dev"
  step "3c. loss: $dev vs CPU" 60 "$py" -c "
import csv, sys
def first(path):
    row = next(csv.DictReader(open(path)))
    return float(row['loss'])
cpu, dev = first('$work/train_cpu/metrics.csv'), first('$work/train_dev/metrics.csv')
rel = abs(dev - cpu) / abs(cpu)
print(f'step-1 loss: cpu {cpu:.6f}, $dev {dev:.6f}, relative difference {rel:.2e}')
sys.exit(0 if rel < 0.05 else 1)"

  if [ "$dev" = cuda ]; then
    # The nccl.h this build was compiled against must be the libnccl LibTorch loaded (docs/distributed.md, "NCCL").
    step "4a. NCCL header = loaded libnccl" 60 "$py" -c "
import re, subprocess, sys
out = subprocess.run(['$bin/trig_info', '--no-blas-check'], capture_output=True, text=True).stdout
m = re.search(r'^NCCL header ([0-9.]+), runtime ([0-9.]+)$', out, re.M)
print(m.group(0) if m else out)
sys.exit(0 if m and m.group(1) == m.group(2) else 1)"
    step "4. NCCL all-reduce, one rank" 180 env MASTER_ADDR=127.0.0.1 MASTER_PORT=29531 "$bin/trig_bench" --device cuda \
      allreduce --mb 256 --reps 20
  else
    step "4. all-reduce, one rank (CPU backend)" 180 env MASTER_ADDR=127.0.0.1 MASTER_PORT=29531 "$bin/trig_bench" --device cpu \
      allreduce --mb 16 --reps 5
  fi

  local ckpt
  ckpt="$(ls -d "$work"/train_dev/checkpoints/step_* 2>/dev/null | sort | tail -n 1)"
  step "5a. TorchScript export on $dev, reload and compare" 300 "$bin/trig_export" --config "$ROOT/configs/train/synthetic_tiny.yaml" \
    --checkpoint "$ckpt" --frames 2 --cameras 6 --height 126 --width 224 --output "$work/tiny_$dev.pt" --check --device "$dev"
  step "5b. torch.jit.load in Python on $dev" 120 "$py" -c "
import torch
m = torch.jit.load('$work/tiny_$dev.pt', map_location='$dev')
out = m(torch.rand(1, 12, 3, 126, 224, device='$dev'))
print('outputs', [tuple(t.shape) for t in out], 'finite', all(bool(torch.isfinite(t).all()) for t in out))"

  # 6. Forward time of the paper's model (random weights); the dry run uses `tiny` at small sizes.
  local fcfg="$ROOT/configs/model/trig_large.yaml" size=(--height 294 --width 518) views=(2 21) reps=2
  if [ "$dev" != cuda ]; then fcfg="$ROOT/configs/model/tiny.yaml"; size=(--height 126 --width 224); views=(2 4); reps=1; fi
  for t in "${views[@]}"; do
    for kernel in sdpa chunked; do
      step "6. forward $(basename "$fcfg" .yaml), 6x$t views, $kernel" 400 "$bin/trig_bench" --device "$dev" forward --config "$fcfg" \
        --set "model.attention=$kernel" --frames "$t" --cameras 6 "${size[@]}" --reps "$reps"
    done
  done
  # 7. The chunked stream over a drive (docs/streaming.md); random weights: speed and memory only.
  local scfg="$ROOT/configs/model/trig_large.yaml" ssize=(--height 294 --width 518) sframes=64 sbf16=(--bf16)
  if [ "$dev" != cuda ]; then scfg="$ROOT/configs/model/tiny.yaml"; ssize=(--height 98 --width 168); sframes=12; sbf16=(); fi
  "$bin/trig_synth" --output "$work/drive" --scenes 1 --frames "$sframes" --cameras 6 --width "${ssize[3]}" --height "${ssize[1]}" \
    --seed 5 > "$work/drive.log" 2>&1 || { say "trig_synth (drive) failed: $(tail -n 3 "$work/drive.log")"; failures=$((failures + 1)); }
  "$bin/trig_convert" --init --config "$scfg" --output "$work/stream_weights.safetensors" > "$work/init.log" 2>&1 ||
    { say "trig_convert --init failed: $(tail -n 3 "$work/init.log")"; failures=$((failures + 1)); }
  local sdir
  sdir="$(ls -d "$work"/drive/synth-* 2>/dev/null | head -n 1)"
  step "7a. stream $(basename "$scfg" .yaml), 6x$sframes timestamps, L 8 O 2 ${sbf16[*]}" 500 "$bin/trig_infer" --device "$dev" \
    --config "$scfg" --checkpoint "$work/stream_weights.safetensors" --scene "$sdir" --output "$work/stream" \
    "${ssize[@]}" --stream --segment 8 --overlap 2 --no-maps "${sbf16[@]}"
  step "7b. stream statistics" 60 "$py" -c "
import json
s = json.load(open('$work/stream/$(basename "$sdir")/stream_stats.json'))
print('timestamps/s %.2f, latency p50 %.3f s p95 %.3f s, peak allocated %s MB, peak RSS %.0f MB, %d segments' % (
    s['timestamps_per_s'], s['latency_s']['p50'], s['latency_s']['p95'], s.get('device_peak_allocated_mb', 'n/a'),
    s['peak_rss_mb'], s['segments']))"
  # 8. The causal stream (docs/streaming.md "Causal TRIG"): random weights, the causal mode on.
  for k in 8 16; do
    step "8a. causal stream $(basename "$scfg" .yaml), 6x$sframes timestamps, K $k, L 32 O 4 ${sbf16[*]}" 500 "$bin/trig_infer" \
      --device "$dev" --config "$scfg" --checkpoint "$work/stream_weights.safetensors" --set model.causal.enabled=true \
      --set model.causal.window=$k --set model.prior.scale=rig --scene "$sdir" --output "$work/causal_$k" "${ssize[@]}" \
      --stream --stream-mode causal --segment 32 --overlap 4 --no-maps "${sbf16[@]}"
    step "8b. causal stream statistics, K $k" 60 "$py" -c "
import json
s = json.load(open('$work/causal_$k/$(basename "$sdir")/stream_stats.json'))
print('K $k: timestamps/s %.2f, latency p50 %.3f s p95 %.3f s, cache %.0f MB, peak allocated %s MB, peak RSS %.0f MB' % (
    s['timestamps_per_s'], s['latency_s']['p50'], s['latency_s']['p95'], s.get('cache_mb', 0),
    s.get('device_peak_allocated_mb', 'n/a'), s['peak_rss_mb']))"
  done
  # 9. ONNX (docs/export.md): the golden configuration exported with its weights, run by ONNX Runtime's
  # CUDA execution provider where this Python has onnxruntime-gpu (the step says so otherwise), against
  # the golden outputs; then the medium VGGT-mode forward's file, timed.
  step "9a. ONNX export of the golden configuration" 300 "$bin/trig_export" --config "$gcfg" --checkpoint "$g/weights.safetensors" \
    --frames 3 --cameras 1 --height 126 --width 224 --format onnx --output "$work/golden.onnx" --check
  if "$py" -c 'import onnxruntime as o, sys; sys.exit("CUDAExecutionProvider" not in o.get_available_providers())' 2> /dev/null; then
    step "9b. ONNX Runtime CUDA, golden parity" 300 bash -c "'$py' '$ROOT/tests/python/run_onnx.py' '$work/golden.onnx' \
      '$g/inputs.safetensors' '$work/golden_ort.safetensors' --provider cuda && \
      '$py' '$ROOT/scripts/compare_outputs.py' '$g/outputs.safetensors' '$work/golden_ort.safetensors' 1e-4"
    step "9c. ONNX Runtime CUDA, medium VGGT-mode forward (6 views 294x518), fp32 and fp16" 600 bash -c "
      for p in fp32 fp16; do
        flag=; [ \$p = fp16 ] && flag=--fp16
        '$bin/trig_export' --config '$ROOT/configs/model/vggt_1b.yaml' --set model.embed_dim=384 --set model.num_heads=6 \
          --set model.depth=8 --set model.backbone.depth=4 --set model.backbone.num_heads=6 --set 'model.dpt.layers=[1,3,5,7]' \
          --set model.schedule=vggt --set model.prior.type=none --set 'model.rig_layers=[]' --random-weights --frames 6 \
          --cameras 1 --height 294 --width 518 --format onnx \$flag --output '$work/medium_'\$p.onnx || exit 1
        '$py' '$ROOT/tests/python/run_onnx.py' '$work/medium_'\$p.onnx random '$work/medium_out.safetensors' --provider cuda \
          --repeat 5 || exit 1
      done"
  else
    say ""
    say "### 9b. ONNX Runtime CUDA: skipped, $py has no onnxruntime with the CUDA execution provider (onnxruntime-gpu)"
  fi
  # 10. The long learning recipe (configs/train/synthetic_learn_long.yaml, docs/learning.md) on $dev under
  # bf16 autocast for TRIG_GPU_TRAIN_SECONDS (240; the dry run 20): as many steps as that allows, stopped
  # by SIGINT (trig_train then writes its checkpoint and exits 0), then scored with trig_eval on 8
  # held-out scenes of 4 seeds (2000, 2001, 2002, 2003: 2 scenes each) at the recipe's 168×98. The
  # schedule keeps train.steps (TRIG_GPU_TRAIN_STEPS, 5000: the recipe's), so a short budget stops mid-schedule.
  local train_s="${TRIG_GPU_TRAIN_SECONDS:-240}" tscenes=64 tframes=12 hsize=(--width 336 --height 196)
  [ "$dev" = cpu ] && train_s="${TRIG_GPU_TRAIN_SECONDS:-20}" && tscenes=2 && tframes=4
  "$bin/trig_synth" --output "$work/learn/train" --scenes $tscenes --frames $tframes --seed 100 "${hsize[@]}" > "$work/learn.log" 2>&1 &&
    "$bin/trig_synth" --output "$work/learn/val" --scenes 1 --frames 4 --seed 900 "${hsize[@]}" >> "$work/learn.log" 2>&1 ||
    { say "trig_synth failed: $(tail -n 3 "$work/learn.log")"; failures=$((failures + 1)); }
  for seed in 2000 2001 2002 2003; do
    "$bin/trig_synth" --output "$work/learn/heldout/synthetic" --scenes 2 --frames 4 --seed $seed "${hsize[@]}" \
      >> "$work/learn.log" 2>&1 || failures=$((failures + 1))
  done
  step "10a. long recipe on $dev, bf16, ${train_s} s" $((train_s + 120)) bash -c "
    timeout -s INT $train_s '$bin/trig_train' --device $dev --config '$ROOT/configs/train/synthetic_learn_long.yaml' --no-progress \
      --output '$work/learn/run' --set 'data.datasets=[{type: prepared, root: $work/learn/train}]' \
      --set 'val_data.datasets=[{type: prepared, root: $work/learn/val}]' --set train.bf16=true \
      --set train.steps=${TRIG_GPU_TRAIN_STEPS:-5000} --set train.val_every=0; rc=\$?
    [ \$rc -eq 0 ] || [ \$rc -eq 124 ] || exit \$rc
    '$py' -c \"
import csv
rows = list(csv.DictReader(open('$work/learn/run/metrics.csv')))
secs = [float(r['step_seconds']) for r in rows if r.get('step_seconds')]
print('%d steps in %.0f s of steps: %.2f steps/s (median step %.3f s)' % (int(rows[-1]['step']), sum(secs), len(secs) / max(sum(secs), 1e-9), sorted(secs)[len(secs) // 2]))\""
  local ckpt
  ckpt="$(ls -d "$work"/learn/run/checkpoints/step_* 2> /dev/null | sort | tail -n 1)"
  if [ -n "$ckpt" ]; then
    step "10b. held-out score (8 scenes, 4 seeds) of $(basename "$ckpt")" 600 bash -c "'$bin/trig_eval' --device $dev \
      --config '$work/learn/run/config.yaml' --checkpoint '$ckpt' --benchmark synthetic --data-root '$work/learn/heldout' \
      --output '$work/learn/eval' --set eval.clip_frames=2 --set eval.resize.width=168 --set eval.resize.height=98 \
      --set eval.points=depth > /dev/null && cat '$work/learn/eval/results.md'"
  else
    say ""; say "### 10b. held-out score: no checkpoint was written"; failures=$((failures + 1))
  fi
  say ""
  say "failed steps: $failures"
  rm -rf "$work"
  echo "gpu_check: report in $report"
  [ "$failures" -eq 0 ]
}

case "$MODE" in
  bundle) bundle ;;
  run) run_checks "$@" ;;
  *) echo "usage: $0 bundle [DIR] | run [DIR] [REPORT]" >&2; exit 2 ;;
esac
