#!/usr/bin/env bash
# The long run: every fuzz target of a TRIG_FUZZ build for TIME_PER_TARGET seconds, JOBS targets at a
# time (default 2, one per core), then one line per target: executions, coverage (libFuzzer's cov:
# and ft: at the end of the run) and findings.
#
#   fuzz/run_all.sh TIME_PER_TARGET [JOBS] [BUILD_DIR]      (BUILD_DIR default: build-fuzz)
#
# TRIG_FUZZ_RUNS=N also stops each target after N executions (the long run: TRIG_FUZZ_RUNS=1000000 and 600 s).
#
# Each target runs through fuzz/run_target.cmake with its output in $TRIG_FUZZ_OUT/<name>
# (default BUILD_DIR/fuzz/long/<name>): corpus/ grows from run to run (it is kept), findings/ holds
# crash-*, leak-*, timeout-*, oom-* and slow-unit-* files, fuzz.log is libFuzzer's log. Exit status:
# 1 when any target has findings.
set -euo pipefail

if [[ $# -lt 1 || ! $1 =~ ^[0-9]+$ ]]; then
  echo "usage: $0 TIME_PER_TARGET [JOBS] [BUILD_DIR]" >&2
  exit 2
fi
time_per_target=$1
parallel=${2:-2}
build=${3:-build-fuzz}
here=$(cd "$(dirname "$0")" && pwd)
out=${TRIG_FUZZ_OUT:-$build/fuzz/long}

shopt -s nullglob
configs=("$build"/fuzz/targets/*.cmake)
if [[ ${#configs[@]} -eq 0 ]]; then
  echo "$0: no fuzz targets in $build (configure it with -DTRIG_FUZZ=ON and build it first; see fuzz/README.md)" >&2
  exit 2
fi
mkdir -p "$out"
out=$(cd "$out" && pwd)

run_one() {
  local config=$1 name
  name=$(basename "$config" .cmake)
  mkdir -p "$out/$name"
  local start=$SECONDS
  if cmake -DCONFIG="$config" -DTIME="$time_per_target" -DRUNS="${TRIG_FUZZ_RUNS:-}" -DOUT="$out/$name" -DKEEP=1 -P "$here/run_target.cmake" \
      >"$out/$name/driver.log" 2>&1; then
    echo "done: $name ($((SECONDS - start)) s)"
  else
    echo "done: $name (failed, see $out/$name/driver.log)"
  fi
  echo $((SECONDS - start)) >"$out/$name/seconds"
}

echo "fuzzing ${#configs[@]} targets for ${time_per_target} s each, $parallel at a time; output in $out"
for config in "${configs[@]}"; do
  while [[ $(jobs -rp | wc -l) -ge $parallel ]]; do wait -n || true; done
  run_one "$config" &
done
wait

status=0
printf '\n%-20s %12s %8s %8s %8s %9s\n' target executions seconds cov ft findings
for config in "${configs[@]}"; do
  name=$(basename "$config" .cmake)
  log=$out/$name/fuzz.log
  executions=- cov=- ft=- seconds=-
  [[ -f $out/$name/seconds ]] && seconds=$(<"$out/$name/seconds")
  if [[ -f $log ]]; then
    executions=$(sed -n 's/^stat::number_of_executed_units: *\([0-9]*\).*/\1/p' "$log" | tail -n 1)
    line=$(grep -o 'cov: [0-9]* ft: [0-9]*' "$log" | tail -n 1 || true)
    if [[ -n $line ]]; then
      read -r _ cov _ ft <<<"$line"
    fi
  fi
  findings=("$out/$name"/findings/{crash,leak,timeout,oom,slow-unit}-*)
  printf '%-20s %12s %8s %8s %8s %9s\n' "$name" "${executions:--}" "$seconds" "$cov" "$ft" "${#findings[@]}"
  for f in "${findings[@]}"; do
    echo "    $f"
  done
  if [[ ${#findings[@]} -gt 0 ]]; then
    status=1
  fi
done
exit $status
