#!/usr/bin/env bash
# Starts N local ranks of trig_train (data parallel; ZeRO-1 with --set train.distributed.zero1=true),
# as torchrun --standalone would: RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT per process.
#
#   scripts/launch_local.sh 2 --config configs/train/synthetic_tiny.yaml --output runs/tiny2
#
# Threads: each rank gets cores / N unless --threads is given. Ranks other than 0 log warnings only;
# their output goes to <output>/rank<r>.log. If any rank fails, the others are stopped and the script
# exits with that rank's status.
set -euo pipefail
if [[ $# -lt 2 || ! "$1" =~ ^[0-9]+$ || "$1" -lt 1 ]]; then
  echo "usage: $0 N trig_train-arguments..." >&2
  exit 2
fi
N=$1
shift
cd "$(dirname "$0")/.."
TRAIN=${TRIG_TRAIN:-${BUILD_DIR:-build}/tools/trig_train}
[[ -x "$TRAIN" ]] || { echo "$0: $TRAIN not found (build first, or set TRIG_TRAIN)" >&2; exit 2; }
OUTPUT=runs/train
THREADS=""
args=("$@")
for ((i = 0; i < ${#args[@]}; i++)); do
  [[ "${args[i]}" == "--output" ]] && OUTPUT=${args[i + 1]}
  [[ "${args[i]}" == "--threads" ]] && THREADS=${args[i + 1]}
done
if [[ -z "$THREADS" ]]; then
  THREADS=$(( $(nproc) / N ))
  (( THREADS >= 1 )) || THREADS=1
  args+=(--threads "$THREADS")
fi
mkdir -p "$OUTPUT"
export MASTER_ADDR=${MASTER_ADDR:-127.0.0.1}
export MASTER_PORT=${MASTER_PORT:-$(( 20000 + RANDOM % 20000 ))}
export WORLD_SIZE=$N
pids=()
for ((r = 0; r < N; r++)); do
  if (( r == 0 )); then
    RANK=$r LOCAL_RANK=$r "$TRAIN" "${args[@]}" &
  else
    RANK=$r LOCAL_RANK=$r "$TRAIN" "${args[@]}" > "$OUTPUT/rank$r.log" 2>&1 &
  fi
  pids+=($!)
done
trap 'kill -INT "${pids[@]}" 2>/dev/null || true' INT TERM
status=0
for ((r = 0; r < N; r++)); do
  s=0
  wait "${pids[r]}" || s=$?
  if (( s != 0 )); then
    if (( status == 0 )); then
      status=$s
      echo "$0: rank $r exited with status $s" >&2
    fi
    kill "${pids[@]}" 2>/dev/null || true
  fi
done
exit $status
