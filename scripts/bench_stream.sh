#!/usr/bin/env bash
# Whole-drive benchmark (docs/benchmarks.md, "Streaming"): the tiny model at 168x98, 6 cameras, on one
# synthetic drive of 400 timestamps; for N = 50, 100, 200, 400 the chunked stream (--stream, L = 4,
# O = 1) and one batch clip of N timestamps (--scene --frames N) as far as it fits, each in its own
# process so each peak RSS is its own. Prints a Markdown table.
#   [CONFIG=learn/config.yaml] bash scripts/bench_stream.sh [BUILD_DIR] [OUT] [CHECKPOINT]   (random tiny weights without one)
# BATCH_MAX (default 100): the largest N tried as one batch clip (its Rig layers attend over all 6·N
# views; N = 400 takes 6.5 minutes and 4 GB on 2 cores).
set -euo pipefail
cd "$(dirname "$0")/.."
T=${1:-build}/tools
OUT=${2:-bench_stream_out}
CKPT=${3:-}
THREADS=${THREADS:-2}
BATCH_MAX=${BATCH_MAX:-100}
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
rss_of() { grep "Maximum resident set size" "$1" | awk '{print $NF/1024}'; }
echo "| N | stream timestamps/s | stream peak RSS (MB) | batch clip timestamps/s | batch clip peak RSS (MB) |"
echo "|---|---|---|---|---|"
for n in 50 100 200 400; do
  rm -rf "$OUT/stream_$n"
  /usr/bin/time -v "$T/trig_infer" --config "$CONFIG" --checkpoint "$CKPT" --scene "$SCENE" --output "$OUT/stream_$n" \
    --height 98 --width 168 --stream --segment 4 --overlap 1 --max-frames "$n" --threads "$THREADS" --log-level warn \
    > "$OUT/stream_$n.log" 2>&1
  s_rate=$(python3 -c "import json;print('%.2f'%json.load(open('$OUT/stream_$n/synth-s11-0000/stream_stats.json'))['timestamps_per_s'])")
  s_rss=$(rss_of "$OUT/stream_$n.log")
  b_rate="—"; b_rss="—"
  if [ "$n" -le "$BATCH_MAX" ]; then
    rm -rf "$OUT/batch_$n"
    # One clip of the first N timestamps: a scene cut to N frames.
    python3 scripts/cut_scene.py "$SCENE" "$OUT/scene_$n" "$n"
    t0=$(date +%s.%N)
    if /usr/bin/time -v "$T/trig_infer" --config "$CONFIG" --checkpoint "$CKPT" --scene "$OUT/scene_$n" --output "$OUT/batch_$n" \
      --height 98 --width 168 --frames "$n" --threads "$THREADS" --log-level warn > "$OUT/batch_$n.log" 2>&1; then
      t1=$(date +%s.%N)
      b_rate=$(python3 -c "print('%.2f'%($n/($t1-$t0)))")
      b_rss=$(rss_of "$OUT/batch_$n.log")
    else
      b_rate="failed"; b_rss=$(rss_of "$OUT/batch_$n.log")
    fi
  fi
  echo "| $n | $s_rate | $s_rss | $b_rate | $b_rss |"
done
