#!/usr/bin/env bash
# Causal-stream benchmark (docs/benchmarks.md, "Causal stream"): the tiny model at 168x98, 6 cameras,
# on one synthetic drive of 400 timestamps; for N = 50, 100, 200, 400 the causal stream for each K in
# WINDOWS (--stream-mode causal, segments of SEGMENT = 32 with OVERLAP = 4), the chunked stream (L = 4,
# O = 1) and, up to BATCH_MAX, one batch clip of N timestamps — each in its own process, one after the
# other, so each peak RSS is its own and no two share the machine. Prints a Markdown table.
#   [CONFIG=causal/config.yaml] bash scripts/bench_causal.sh [BUILD_DIR] [OUT] [CHECKPOINT]   (random tiny weights without one)
set -euo pipefail
cd "$(dirname "$0")/.."
T=${1:-build}/tools
OUT=${2:-bench_causal_out}
CKPT=${3:-}
THREADS=${THREADS:-2}
BATCH_MAX=${BATCH_MAX:-100}
WINDOWS=${WINDOWS:-4 8 16}
SIZES=${SIZES:-50 100 200 400}
SEGMENT=${SEGMENT:-32}
OVERLAP=${OVERLAP:-4}
CONFIG=${CONFIG:-configs/model/tiny.yaml}
mkdir -p "$OUT"
echo "# $(date -u +%Y-%m-%dT%H:%MZ) $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $THREADS threads"
if [ ! -f "$OUT/drive/synth-s11-0000/scene.json" ]; then
  "$T/trig_synth" --output "$OUT/drive" --scenes 1 --frames 400 --cameras 6 --width 168 --height 98 --seed 11 --log-level warn
fi
SCENE="$OUT/drive/synth-s11-0000"
if [ -z "$CKPT" ]; then
  CKPT="$OUT/tiny_random.safetensors"
  [ -f "$CKPT" ] || "$T/trig_convert" --init --config "$CONFIG" --output "$CKPT" --log-level warn
fi
CAUSAL="--set model.causal.enabled=true --set model.prior.scale=rig"
PLAIN="--set model.causal.enabled=false"  # the chunked and batch rows run the non-causal forward
rss_of() { grep "Maximum resident set size" "$1" | awk '{print $NF/1024}'; }
stats_of() {  # timestamps/s, latency p50, p95, cache MB
  python3 -c "import json;s=json.load(open('$1'));l=s['latency_s'];print('| %.2f | %.3f | %.3f | %s' % (s['timestamps_per_s'], l['p50'], l['p95'], ('%.1f' % s['cache_mb']) if 'cache_mb' in s else '—'))"
}
echo "| N | mode | timestamps/s | latency p50 (s) | latency p95 (s) | cache (MB) | peak RSS (MB) |"
echo "|---|---|---|---|---|---|---|"
for n in $SIZES; do
  for k in $WINDOWS; do
    rm -rf "$OUT/causal_${k}_$n"
    /usr/bin/time -v "$T/trig_infer" --config "$CONFIG" --checkpoint "$CKPT" $CAUSAL --set model.causal.window="$k" \
      --scene "$SCENE" --output "$OUT/causal_${k}_$n" --height 98 --width 168 --stream --stream-mode causal \
      --segment "$SEGMENT" --overlap "$OVERLAP" --max-frames "$n" --threads "$THREADS" --log-level warn > "$OUT/causal_${k}_$n.log" 2>&1
    echo "| $n | causal K=$k (L=$SEGMENT, O=$OVERLAP) $(stats_of "$OUT/causal_${k}_$n/synth-s11-0000/stream_stats.json") | $(rss_of "$OUT/causal_${k}_$n.log") |"
  done
  rm -rf "$OUT/chunked_$n"
  /usr/bin/time -v "$T/trig_infer" --config "$CONFIG" --checkpoint "$CKPT" $PLAIN --scene "$SCENE" --output "$OUT/chunked_$n" \
    --height 98 --width 168 --stream --segment 4 --overlap 1 --max-frames "$n" --threads "$THREADS" --log-level warn \
    > "$OUT/chunked_$n.log" 2>&1
  echo "| $n | chunked (L=4, O=1) $(stats_of "$OUT/chunked_$n/synth-s11-0000/stream_stats.json") | $(rss_of "$OUT/chunked_$n.log") |"
  if [ "$n" -le "$BATCH_MAX" ]; then
    rm -rf "$OUT/batch_$n"
    python3 scripts/cut_scene.py "$SCENE" "$OUT/scene_$n" "$n"
    t0=$(date +%s.%N)
    /usr/bin/time -v "$T/trig_infer" --config "$CONFIG" --checkpoint "$CKPT" $PLAIN --scene "$OUT/scene_$n" --output "$OUT/batch_$n" \
      --height 98 --width 168 --frames "$n" --threads "$THREADS" --log-level warn > "$OUT/batch_$n.log" 2>&1
    t1=$(date +%s.%N)
    echo "| $n | batch clip (non-causal) | $(python3 -c "print('%.2f'%($n/($t1-$t0)))") | $(python3 -c "print('%.1f'%($t1-$t0))") (whole clip) | — | — | $(rss_of "$OUT/batch_$n.log") |"
  fi
done
