#!/usr/bin/env bash
# Training benchmarks of docs/benchmarks.md ("Training"): step time and peak memory of `tiny` at 6x4
# views (294x518), with and without activation checkpointing; 1 vs 2 ranks (data parallel and ZeRO-1)
# on `tiny` with bytes communicated; FULL=1 adds `trig_large` at 6x2 views (one step takes ~12 min).
# Needs the demo's synthetic scenes (bash scripts/demo.sh, or trig_synth into demo_out/synthetic).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${1:-build}
OUT=${BENCH_OUT:-/tmp/trig_bench_train}
T=$BUILD/tools
rm -rf "$OUT" && mkdir -p "$OUT"
mean_step() {  # mean step_seconds over all rows but the first (warm-up) of a metrics.csv
  awk -F, 'NR==1{for(i=1;i<=NF;i++) if($i=="step_seconds") c=i; next} NR>2{s+=$c; n++} END{printf "%.2f s/step over %d steps", s/n, n}' "$1"
}
peak() { grep "Maximum resident" "$1" | awk '{printf "%.2f GB", $6/1048576}'; }
COMMON=(--config configs/train/synthetic_tiny.yaml --no-progress --set train.val_every=0 --set train.plot=false --set train.log_every=1)

for ckpt in false true; do
  /usr/bin/time -v "$T/trig_train" "${COMMON[@]}" --output "$OUT/tiny_$ckpt" --set train.steps=4 --set train.optim.pct_start=0.5 \
    --set data.clip.frames=4 --set data.resize.width=518 --set data.resize.height=294 --set model.checkpoint_activations=$ckpt \
    > "$OUT/tiny_$ckpt.log" 2>&1
  echo "tiny 6x4 @294x518, checkpoint_activations=$ckpt: $(mean_step "$OUT/tiny_$ckpt/metrics.csv"), peak RSS $(peak "$OUT/tiny_$ckpt.log")"
done

D=(--set train.steps=8 --set train.optim.pct_start=0.25 --set data.jitter.probability=0 --set train.batch_size=2)
"$T/trig_train" "${COMMON[@]}" "${D[@]}" --output "$OUT/rank1" --threads 2 > "$OUT/rank1.log" 2>&1
echo "1 rank  (2 threads), global batch 2: $(mean_step "$OUT/rank1/metrics.csv")"
for zero in false true; do
  MASTER_PORT=$(( 30000 + RANDOM % 20000 )) scripts/launch_local.sh 2 "${COMMON[@]}" "${D[@]}" --output "$OUT/rank2_$zero" --threads 1 \
    --set train.distributed.zero1=$zero > "$OUT/rank2_$zero.log" 2>&1
  echo "2 ranks (1 thread each), global batch 2, zero1=$zero: $(mean_step "$OUT/rank2_$zero/metrics.csv"); $(grep -o 'put .* MiB per step[^)]*' "$OUT/rank2_$zero.log")"
done

if [[ "${FULL:-0}" == 1 ]]; then
  cat > "$OUT/large.yaml" <<YAML
_base_: [$PWD/configs/model/trig_large.yaml, $PWD/configs/data/synthetic.yaml]
model: {checkpoint_activations: true}
data:
  datasets: [{type: prepared, root: $PWD/demo_out/synthetic, weight: 1.0}]
  clip: {frames: 2}
  resize: {width: 518, height: 294}
train: {steps: 1, batch_size: 1, log_every: 1, plot: false, checkpoint_every: 100}
YAML
  /usr/bin/time -v "$T/trig_train" --config "$OUT/large.yaml" --output "$OUT/large" --no-progress > "$OUT/large.log" 2>&1 || true
  echo "trig_large 6x2 @294x518 (checkpoint_activations): $(grep -o '[0-9.]* s/step' "$OUT/large.log" | head -1), peak RSS $(peak "$OUT/large.log")"
fi
