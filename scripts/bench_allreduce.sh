#!/usr/bin/env bash
# Store-backend collectives (docs/distributed.md, "Collectives through the store"): W = 2, 3, 4 local
# ranks of `trig_bench allreduce` on the CPU, one thread each, MB MiB of float32 per rank; for the
# data-parallel all-reduce and ZeRO-1's reduce-scatter (25 MiB rounds). Prints a Markdown table:
# algorithm bandwidth (buffer bytes / seconds per collective, rank 0), and the store server's peak
# memory = rank 0's peak RSS (it serves the store) minus the largest peak RSS of the other ranks.
#   [BASELINE=other/trig_bench] bash scripts/bench_allreduce.sh [BUILD_DIR] [MB] [REPS]
# BASELINE: a trig_bench of another build (e.g. an older commit), run right before this build's on
# every row, so that the two are compared in one invocation on the same idle machine.
set -euo pipefail
cd "$(dirname "$0")/.."
BENCH=${1:-build}/tools/trig_bench
MB=${2:-64}
REPS=${3:-5}
echo "# $(date -u +%Y-%m-%dT%H:%MZ) $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $MB MiB per rank, $REPS reps"
echo "| W | collective | build | backend | seconds | GB/s (buffer / time) | rank 0 peak RSS (MB) | other ranks' peak RSS (MB) | server peak (MB) |"
echo "|---|---|---|---|---|---|---|---|---|"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
run_row() {  # BINARY LABEL COLLECTIVE W
  local bin=$1 label=$2 collective=$3 w=$4 port=$((20000 + RANDOM % 20000)) pids=()
  for ((r = 0; r < w; r++)); do
    RANK=$r WORLD_SIZE=$w LOCAL_RANK=$r MASTER_ADDR=127.0.0.1 MASTER_PORT=$port \
      "$bin" --threads 1 --log-level warn allreduce --mb "$MB" --reps "$REPS" --collective "$collective" > "$tmp/r$r" 2>&1 &
    pids+=($!)
  done
  for p in "${pids[@]}"; do wait "$p"; done
  python3 - "$tmp" "$w" "$collective" "$label" <<'PY'
import re, sys
tmp, w, coll, label = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
rows = []
for r in range(w):
    text = open(f"{tmp}/r{r}").read()
    rows.append(dict(re.findall(r"(\w+)=(\S+)", text.strip().splitlines()[-1])))
r0 = rows[0]
rss = lambda m: float(m.get("peak_rss_mb", "nan"))
others = max(rss(m) for m in rows[1:])
print(f"| {w} | {coll} | {label} | {r0['backend']} | {float(r0['seconds']):.3f} | {float(r0['gb_per_s']):.2f} | "
      f"{rss(r0):.0f} | {others:.0f} | {rss(r0) - others:.0f} |")
PY
}
for collective in all_reduce reduce_scatter; do
  for w in 2 3 4; do
    [[ -n "${BASELINE:-}" ]] && run_row "$BASELINE" baseline "$collective" "$w"
    run_row "$BENCH" this "$collective" "$w"
  done
done
