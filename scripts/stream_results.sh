#!/usr/bin/env bash
# The chunked-vs-causal results table of docs/streaming.md ("Causal TRIG: results"): one held-out drive
# streamed by the learning recipe's checkpoint (chunked, L = its clip length) and by its causal
# fine-tune (causal, L = its clip length; and chunked, to separate the weights from the stream mode),
# each with the full prior and with the rig only, every run scored by trig_eval --drive (which reads the
# per-view depth maps, so every writer stays on). Runs one
# after the other (timestamps/s and peak RSS are each run's own). Prints a Markdown table.
#   bash scripts/stream_results.sh LEARN_OUT CAUSAL_OUT DATA_ROOT SCENE OUT      (BUILD_DIR=build)
# e.g. LEARN_OUT=learn (scripts/learn_synthetic.sh), CAUSAL_OUT=causal (scripts/train_causal.sh),
# DATA_ROOT=data with data/drive/synth-s4242-0000 from
#   trig_synth --output data/drive --scenes 1 --frames 200 --cameras 6 --width 336 --height 196 --seed 4242
set -euo pipefail
cd "$(dirname "$0")/.."
if [[ $# -ne 5 ]]; then
  echo "usage: $0 LEARN_OUT CAUSAL_OUT DATA_ROOT SCENE OUT" >&2
  exit 2
fi
LEARN=$1 CAUSAL=$2 DATA=$3 SCENE=$4 OUT=$5
T=${BUILD_DIR:-build}/tools
mkdir -p "$OUT"
echo "# $(date -u +%Y-%m-%dT%H:%MZ) $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
row() {  # NAME CONFIG CHECKPOINT ARGS...
  local name=$1 config=$2 ckpt=$3
  shift 3
  rm -rf "$OUT/$name" "$OUT/eval_$name"
  /usr/bin/time -v "$T/trig_infer" --threads 2 --log-level warn --config "$config" --checkpoint "$ckpt" --scene "$DATA/drive/$SCENE" \
    --output "$OUT/$name" --stream "$@" > "$OUT/$name.log" 2>&1
  "$T/trig_eval" --threads 2 --log-level warn --drive "$OUT/$name" --benchmark synthetic_drive --data-root "$DATA" \
    --output "$OUT/eval_$name" > "$OUT/eval_$name.log" 2>&1
  python3 - "$OUT/eval_$name/results.json" "$OUT/$name/$SCENE/stream_stats.json" "$OUT/$name.log" "$name $*" <<'PY'
import json, re, sys
r = json.load(open(sys.argv[1]))["drives"][0]
s = json.load(open(sys.argv[2]))
rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", open(sys.argv[3]).read()).group(1)) / 1024
rpe = r["rpe"]
f = lambda x, d=3: ("%." + str(d) + "f") % x if isinstance(x, (int, float)) else "—"
print("| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %.0f |" % (
    sys.argv[4], f(r["ate"]["unaligned"]), f(r["ate"]["sim3"]), f(rpe["translation_pct"], 2), f(rpe["rotation_deg_per_100m"], 2),
    f(r["abs_rel"]), f(100 * r["delta_1.25"], 1), f(r["acc"], 2), f(r["comp"], 2), f(s["timestamps_per_s"], 2),
    f(s["latency_s"]["p50"], 3), rss))
PY
}
echo "| run | ATE (m) | ATE Sim(3) (m) | RPE t (%) | RPE r (°/100 m) | Abs Rel | δ<1.25 (%) | Acc (m) | Comp (m) | timestamps/s | latency p50 (s) | peak RSS (MB) |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|"
L_LEARN=$(python3 -c "import yaml;print(yaml.safe_load(open('$LEARN/config.yaml'))['data']['clip']['frames'])" 2>/dev/null || echo 2)
L_CAUSAL=$(python3 -c "import yaml;print(yaml.safe_load(open('$CAUSAL/config.yaml'))['data']['clip']['frames'])" 2>/dev/null || echo 5)
for prior in full rig; do
  row "chunked_learn_$prior" "$LEARN/config.yaml" "$LEARN/checkpoint" --segment "$L_LEARN" --overlap 1 --prior $prior
  row "chunked_causalweights_$prior" "$CAUSAL/config.yaml" "$CAUSAL/checkpoint" --segment "$L_CAUSAL" --overlap 1 --prior $prior
  row "causal_$prior" "$CAUSAL/config.yaml" "$CAUSAL/checkpoint" --stream-mode causal --segment "$L_CAUSAL" --overlap 1 --prior $prior
done
