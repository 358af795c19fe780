#!/usr/bin/env bash
# The results table of docs/streaming.md ("Results by prior"): one held-out drive streamed by the
# learning recipe's checkpoint (chunked, L = its clip length) and by its causal fine-tune (causal, L =
# its clip length), each with every prior: the scene's exact ego poses (full), the same poses drifted by
# 1 %/0.1°, 5 %/0.25° and 5 %/1° per 100 m (--simulate-drift, fused with the model's own motion in the
# pose graph, its σ the step error the rig-only row of the same stream measured), the rig only, and
# none. Every run is scored by trig_eval --drive (which reads the per-view depth maps, so every writer
# stays on), with the odometry's own ATE/RPE beside the output's where odometry was fed in. Runs one
# after the other (timestamps/s and peak RSS are each run's own). Prints a Markdown table; the
# top-down pictures are OUT/eval_<row>/topdown_<SCENE>.png.
#   bash scripts/stream_results.sh LEARN_OUT CAUSAL_OUT DATA_ROOT SCENE OUT      (BUILD_DIR=build)
# e.g. LEARN_OUT=learn (scripts/learn_synthetic.sh), CAUSAL_OUT=causal (scripts/train_causal.sh),
# DATA_ROOT=data with data/drive/synth-s4242-0000 from
#   trig_synth --output data/drive --scenes 1 --frames 200 --cameras 6 --width 336 --height 196 --seed 4242
# ROWS="chunked causal" picks the streams (default both); CAUSAL_OUT "-" skips the causal rows;
# NO_PRIOR_ROW=1 leaves out the rows without a prior (slow: every segment is placed by Sim(3)).
# (The drifting rows need the rig-only row of the same stream: they fuse with its measured σ.)
# VAL_SCENE=<scene under DATA_ROOT/drive> measures the model's motion on that validation drive instead
# (its rig-only stream, row "<stream>_val_rig"): the drifting rows then fuse with its calibrated σ and
# its length factor (--model-length-factor), so nothing of the scored drive is used to fuse it.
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
row() {  # NAME STREAM CONFIG CHECKPOINT ARGS... (ROW_SCENE: the drive, default SCENE)
  local name=$1 stream=$2 config=$3 ckpt=$4 scene=${ROW_SCENE:-$SCENE}
  shift 4
  rm -rf "$OUT/$name" "$OUT/eval_$name"
  /usr/bin/time -v "$T/trig_infer" --threads 2 --log-level warn --config "$config" --checkpoint "$ckpt" --scene "$DATA/drive/$scene" \
    --output "$OUT/$name" --stream "$@" > "$OUT/$name.log" 2>&1 || { echo "| $name | failed: $(tail -n 1 "$OUT/$name.log") |"; return; }
  "$T/trig_eval" --threads 2 --log-level warn --drive "$OUT/$name" --benchmark synthetic_drive --data-root "$DATA" \
    --output "$OUT/eval_$name" > "$OUT/eval_$name.log" 2>&1
  python3 - "$OUT/eval_$name/results.json" "$OUT/$name/$scene/stream_stats.json" "$OUT/$name.log" "$stream" "$PRIOR_LABEL" <<'PY'
import json, re, sys
r = json.load(open(sys.argv[1]))["drives"][0]
s = json.load(open(sys.argv[2]))
rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", open(sys.argv[3]).read()).group(1)) / 1024
rpe, odo = r["rpe"], r.get("odometry")
f = lambda x, d=3: ("%." + str(d) + "f") % x if isinstance(x, (int, float)) else "—"
odometry = "— | — | —" if not odo else "%s | %s | %s" % (f(odo["ate_cam0"]["unaligned"]), f(odo["rpe"]["translation_pct"], 2),
                                                          f(odo["rpe"]["rotation_deg_per_100m"], 2))
step = r.get("step_error", {})
print("| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %.0f |" % (
    sys.argv[4], sys.argv[5], f(r["ate"]["unaligned"]), f(r["ate"]["sim3"]), f(rpe["translation_pct"], 2),
    f(rpe["rotation_deg_per_100m"], 2), odometry, f(step.get("translation_rmse_m")) + " / " + f(step.get("rotation_rmse_deg"), 2),
    f(r["abs_rel"]), f(100 * r["delta_1.25"], 1), f(r["acc"], 2), f(r["comp"], 2), f(s["timestamps_per_s"], 2),
    f(s["latency_s"]["p50"], 3), rss))
PY
}
# The σ of the model edges: the step error (RMS of camera 0's motion per timestamp) of a rig-only row;
# CALIBRATED=1: the RMS after its length factor, and the factor too ("M,DEG F").
sigma() {  # NAME -> "M,DEG" or "M,DEG F"
  python3 -c "import json,sys; e=json.load(open(sys.argv[1]))['drives'][0]['step_error']
cal=sys.argv[2]=='1'; m=e['translation_rmse_m_calibrated' if cal else 'translation_rmse_m']
print('%.4f,%.4f' % (max(m, 1e-3), max(e['rotation_rmse_deg'], 1e-3)) + (' %.4f' % e['length_factor'] if cal else ''))" \
    "$OUT/eval_$1/results.json" "${CALIBRATED:-0}"
}
echo "| stream | prior fed in | ATE (m) | ATE Sim(3) (m) | RPE t (%) | RPE r (°/100 m) | odometry fed in: ATE (m) | RPE t (%) | RPE r (°/100 m) | step error (m / °) | Abs Rel | δ<1.25 (%) | Acc (m) | Comp (m) | timestamps/s | latency p50 (s) | peak RSS (MB) |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
L_LEARN=$(python3 -c "import yaml;print(yaml.safe_load(open('$LEARN/config.yaml'))['data']['clip']['frames'])" 2>/dev/null || echo 2)
L_CAUSAL=$(python3 -c "import yaml;print(yaml.safe_load(open('$CAUSAL/config.yaml'))['data']['clip']['frames'])" 2>/dev/null || echo 5)
for stream in ${ROWS:-chunked causal}; do
  if [[ $stream == chunked ]]; then
    cfg=$LEARN/config.yaml ckpt=$LEARN/checkpoint args=(--segment "$L_LEARN" --overlap 1)
  else
    [[ $CAUSAL == - ]] && continue
    cfg=$CAUSAL/config.yaml ckpt=$CAUSAL/checkpoint args=(--stream-mode causal --segment "$L_CAUSAL" --overlap 1)
  fi
  PRIOR_LABEL="rig only" row "${stream}_rig" "$stream" "$cfg" "$ckpt" "${args[@]}" --prior rig
  PRIOR_LABEL="full (exact odometry)" row "${stream}_full" "$stream" "$cfg" "$ckpt" "${args[@]}" --prior full
  calibration=()
  if [[ -n ${VAL_SCENE:-} ]]; then
    ROW_SCENE=$VAL_SCENE PRIOR_LABEL="rig only, validation drive $VAL_SCENE" row "${stream}_val_rig" "$stream" "$cfg" "$ckpt" "${args[@]}" --prior rig
    read -r s factor <<< "$(CALIBRATED=1 sigma "${stream}_val_rig")"
    calibration=(--model-length-factor "$factor")
    PRIOR_LABEL="rig only, length factor $factor (validation)" row "${stream}_rig_calibrated" "$stream" "$cfg" "$ckpt" "${args[@]}" \
      --prior rig "${calibration[@]}"
  else
    s=$(sigma "${stream}_rig")
  fi
  for drift in 1,0.1 5,0.25 5,1; do
    PRIOR_LABEL="odometry drifting ${drift/,/ %, } °/100 m, fused (σ $s${calibration:+, length factor ${calibration[1]}})" \
      row "${stream}_drift_${drift/,/_}" "$stream" "$cfg" "$ckpt" \
      "${args[@]}" --odometry-drift "$drift" --simulate-drift --drift-seed 1 --model-motion-sigma "$s" "${calibration[@]}"
  done
  [[ ${NO_PRIOR_ROW:-0} == 1 ]] || PRIOR_LABEL="none" row "${stream}_none" "$stream" "$cfg" "$ckpt" "${args[@]}" --prior none
done
