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
# A signal to the launcher (Ctrl-C, scancel, a job's SIGTERM) goes to every rank (trig_train then
# finishes its step and writes a checkpoint); the launcher waits for them (SIGKILL after
# TRIG_STOP_GRACE_S seconds, 30) and exits 128 + the signal's number, never 0.
signalled=0
signal_name=""
on_signal() {  # on_signal NAME NUMBER
  signalled=$2
  signal_name=$1
  kill -"$1" "${pids[@]}" 2>/dev/null || true
}
trap 'on_signal INT 2' INT
trap 'on_signal TERM 15' TERM
rank_of() { for ((r = 0; r < N; r++)); do [[ "${pids[r]}" == "$1" ]] && echo "$r"; done; }
# stop_ranks SIGNAL GRACE_S: sends SIGNAL to the ranks still alive, SIGKILL after GRACE_S seconds;
# reaps them all.
stop_ranks() {
  kill -"$1" "${pids[@]}" 2>/dev/null || true
  for ((i = 0; i < $2 * 10; i++)); do
    alive=0
    for p in "${pids[@]}"; do kill -0 "$p" 2>/dev/null && alive=1; done
    (( alive )) || break
    sleep 0.1
  done
  kill -KILL "${pids[@]}" 2>/dev/null || true
  wait 2>/dev/null || true
}
# As torchrun: the first rank to fail, whichever it is, stops the others and the launcher exits with
# that rank's status. `wait -n` (bash >= 4.3) reaps one rank without saying which (`-p` needs 5.1):
# the reaped one is the rank whose pid is gone; one that exited meanwhile stays a zombie, which
# `kill -0` still finds, until a later `wait -n` reaps it.
status=0
declare -A reaped=()
while (( ${#reaped[@]} < N )); do
  s=0
  wait -n 2>/dev/null || s=$?  # the ranks are its only children
  if (( signalled )); then
    echo "$0: interrupted (signal $signalled); stopping the ranks" >&2
    stop_ranks "$signal_name" "${TRIG_STOP_GRACE_S:-30}"
    exit $((128 + signalled))
  fi
  gone=""
  for p in "${pids[@]}"; do
    [[ -z "${reaped[$p]:-}" ]] && ! kill -0 "$p" 2>/dev/null && { gone=$p; break; }
  done
  if [[ -z "$gone" ]]; then
    (( s == 127 )) && break  # no child left to wait for
    continue
  fi
  reaped[$gone]=1
  if (( s != 0 )); then
    status=$s
    echo "$0: rank $(rank_of "$gone") exited with status $s; stopping the other ranks" >&2
    stop_ranks TERM "${TRIG_KILL_GRACE_S:-5}"
    break
  fi
done
exit $status
