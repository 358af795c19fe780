#!/usr/bin/env bash
# Store-backend collectives (docs/distributed.md, "Collectives through the store"): W = 2, 3, 4 local
# ranks of `trig_bench allreduce` on the CPU, one thread each, MB MiB of float32 per rank; for the
# data-parallel all-reduce and ZeRO-1's reduce-scatter (25 MiB rounds). Prints a Markdown table:
# algorithm bandwidth (buffer bytes / seconds per collective, rank 0), and the store server's peak
# memory = rank 0's peak RSS (it serves the store) minus the largest peak RSS of the other ranks.
#   bash scripts/bench_allreduce.sh [BUILD_DIR] [MB] [REPS]
set -euo pipefail
cd "$(dirname "$0")/.."
BENCH=${1:-build}/tools/trig_bench
MB=${2:-64}
REPS=${3:-5}
echo "# $(date -u +%Y-%m-%dT%H:%MZ) $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $MB MiB per rank, $REPS reps"
echo "| W | collective | backend | seconds | GB/s (buffer / time) | rank 0 peak RSS (MB) | other ranks' peak RSS (MB) | server peak (MB) |"
echo "|---|---|---|---|---|---|---|---|"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for collective in all_reduce reduce_scatter; do
  for w in 2 3 4; do
    port=$((20000 + RANDOM % 20000))
    pids=()
    for ((r = 0; r < w; r++)); do
      RANK=$r WORLD_SIZE=$w LOCAL_RANK=$r MASTER_ADDR=127.0.0.1 MASTER_PORT=$port \
        "$BENCH" allreduce --mb "$MB" --reps "$REPS" --collective "$collective" --threads 1 --log-level warn > "$tmp/r$r" 2>&1 &
      pids+=($!)
    done
    for p in "${pids[@]}"; do wait "$p"; done
    python3 - "$tmp" "$w" "$collective" <<'PY'
import re, sys
tmp, w, coll = sys.argv[1], int(sys.argv[2]), sys.argv[3]
rows = []
for r in range(w):
    text = open(f"{tmp}/r{r}").read()
    m = dict(re.findall(r"(\w+)=(\S+)", text.strip().splitlines()[-1]))
    rows.append(m)
r0 = rows[0]
others = max(float(m["peak_rss_mb"]) for m in rows[1:])
print(f"| {w} | {coll} | {r0['backend']} | {float(r0['seconds']):.3f} | {float(r0['gb_per_s']):.2f} | "
      f"{float(r0['peak_rss_mb']):.0f} | {others:.0f} | {float(r0['peak_rss_mb']) - others:.0f} |")
PY
  done
done
