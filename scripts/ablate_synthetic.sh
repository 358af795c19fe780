#!/usr/bin/env bash
# The paper's ablation table in miniature (docs/learning.md): every variant of
# configs/train/synthetic_ablation/ trained on the same rendered scenes for the same number of steps,
# then scored on the same held-out scenes by trig_eval at the recipe's 168x98 (metric, no alignment,
# points from the depth map and the predicted cameras as the recipe; the no-prior variant, whose
# outputs are in normalised units, with Sim(3) alignment).
#   bash scripts/ablate_synthetic.sh OUT [STEPS]        (default 250 steps per variant; BUILD_DIR=build)
# Writes OUT/<variant>/ (train/, eval/, predictions/), OUT/ablation.md (the table in the paper's
# layout: Abs Rel, delta<1.25, Acc, Comp, AUC@5/15/30, step time), OUT/loss_curves.csv (step, variant,
# loss) and, with numpy and Pillow in the project's .venv (or $PYTHON), OUT/loss_curves.png and
# OUT/qualitative_trig.png (scripts/ablation_figures.py).
set -euo pipefail
cd "$(dirname "$0")/.."
if [[ $# -lt 1 ]]; then
  echo "usage: $0 OUT [STEPS]" >&2
  exit 2
fi
OUT=$1
STEPS=${2:-250}
T=${BUILD_DIR:-build}/tools
variants=(trig vggt no_rig frame_only entangled no_prior vggt_pose_loss)
mkdir -p "$OUT"
if [[ ! -d $OUT/scenes/train ]]; then
  "$T/trig_synth" --threads 2 --log-level warn --output "$OUT/scenes/train" --scenes 8 --frames 12 --seed 100 --width 336 --height 196
  "$T/trig_synth" --threads 2 --log-level warn --output "$OUT/scenes/val" --scenes 1 --frames 4 --seed 900 --width 336 --height 196
  "$T/trig_synth" --threads 2 --log-level warn --output "$OUT/heldout/synthetic" --scenes 2 --frames 4 --seed 2000 --width 336 --height 196
fi
echo "step,variant,loss" >"$OUT/loss_curves.csv"
{
  echo "| variant | Abs Rel | δ<1.25 | Acc (m) | Comp (m) | AUC@5 | AUC@15 | AUC@30 | s/step |"
  echo "|---|---|---|---|---|---|---|---|---|"
} >"$OUT/ablation.md"
for v in "${variants[@]}"; do
  cfg=configs/train/synthetic_ablation/$v.yaml
  echo "ablate: $v ($STEPS steps)"
  rm -rf "$OUT/$v"
  start=$SECONDS
  "$T/trig_train" --threads 2 --no-progress --log-level warn --config "$cfg" --output "$OUT/$v/train" \
    --set "data.datasets=[{type: prepared, root: $OUT/scenes/train}]" \
    --set "val_data.datasets=[{type: prepared, root: $OUT/scenes/val}]" --set train.steps="$STEPS" \
    --set train.checkpoint_every="$STEPS" --set train.val_every="$STEPS"
  per_step=$(awk -v s=$((SECONDS - start)) -v n="$STEPS" 'BEGIN { printf "%.2f", s / n }')
  ckpt=$(ls -d "$OUT/$v"/train/checkpoints/step_* | sort | tail -n 1)
  align=none
  [[ $v == no_prior ]] && align=sim3
  "$T/trig_eval" --threads 2 --log-level warn --config "$OUT/$v/train/config.yaml" --checkpoint "$ckpt" --benchmark synthetic \
    --data-root "$OUT/heldout" --output "$OUT/$v/eval" --save-predictions "$OUT/$v/predictions" --align "$align" --set eval.clip_frames=2 \
    --set eval.resize.width=168 --set eval.resize.height=98 --set eval.points=depth --method "$v"
  # results.csv: one row per benchmark, columns named after the metrics.
  row=$(awk -F, 'NR == 1 { for (i = 1; i <= NF; ++i) col[$i] = i; next }
    NR == 2 { printf "%s | %s | %s | %s | %s | %s | %s", $col["abs_rel"], $col["delta_1.25"], $col["acc"],
              $col["comp"], $col["auc@5"], $col["auc@15"], $col["auc@30"] }' "$OUT/$v/eval/results.csv")
  label=$v
  [[ $align == sim3 ]] && label="$v (Sim(3))"
  echo "| $label | $row | $per_step |" >>"$OUT/ablation.md"
  awk -F, -v v="$v" 'NR == 1 { for (i = 1; i <= NF; ++i) if ($i == "loss") c = i; next } c { print $1 "," v "," $c }' \
    "$OUT/$v/train/metrics.csv" >>"$OUT/loss_curves.csv"
done
cat "$OUT/ablation.md"
PY=${PYTHON:-.venv/bin/python}
[[ -x $PY ]] || PY=python3
if "$PY" -c "import numpy, PIL" 2>/dev/null; then
  "$PY" scripts/ablation_figures.py "$OUT"
else
  echo "ablate: figures skipped ($PY lacks numpy or Pillow: $PY -m pip install numpy pillow)"
fi
