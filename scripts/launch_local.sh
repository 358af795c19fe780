#!/usr/bin/env bash
# Starts N local ranks of trig_train (data parallel; ZeRO-1 with --set train.distributed.zero1=true),
# as torchrun --standalone would: RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT per process.
#
#   scripts/launch_local.sh 2 --config configs/train/synthetic_tiny.yaml --output runs/tiny2
#
# Threads: each rank gets cores / N unless --threads is given. Ranks other than 0 log warnings only;
# their output goes to <output>/rank<r>.log. As soon as any rank fails, the others are stopped and the
# script exits with that rank's status.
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
# As torchrun: the first rank to fail, whichever it is, stops the others (SIGTERM, then SIGKILL after
# TRIG_KILL_GRACE_S seconds), and the launcher exits with that rank's status.
rank_of() { for ((r = 0; r < N; r++)); do [[ "${pids[r]}" == "$1" ]] && echo "$r"; done; }
status=0
left=$N
while (( left > 0 )); do
  s=0
  wait -n -p done_pid "${pids[@]}" || s=$?
  [[ -n "${done_pid:-}" ]] || break  # nothing left to wait for
  left=$((left - 1))
  if (( s != 0 )); then
    status=$s
    echo "$0: rank $(rank_of "$done_pid") exited with status $s; stopping the other ranks" >&2
    kill -TERM "${pids[@]}" 2>/dev/null || true
    for ((i = 0; i < ${TRIG_KILL_GRACE_S:-5} * 10; i++)); do
      alive=0
      for p in "${pids[@]}"; do kill -0 "$p" 2>/dev/null && alive=1; done
      (( alive )) || break
      sleep 0.1
    done
    kill -KILL "${pids[@]}" 2>/dev/null || true
    wait 2>/dev/null || true
    break
  fi
done
exit $status
