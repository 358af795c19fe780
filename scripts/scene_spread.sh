#!/usr/bin/env bash
# Mean and spread over scenes of a trig_eval scenes.csv (docs/learning.md: every held-out number is
# the mean over >= 8 scenes with its sample standard deviation and range):
#   bash scripts/scene_spread.sh OUT/eval/scenes.csv [LABEL]   -> a Markdown table on stdout
set -euo pipefail
if [[ $# -lt 1 || ! -f $1 ]]; then
  echo "usage: $0 scenes.csv [label]  (a trig_eval scenes.csv)" >&2
  exit 2
fi
awk -F, -v label="${2:-}" '
NR == 1 {
  for (i = 1; i <= NF; ++i) col[$i] = i
  split("abs_rel delta_1.25 auc@30 acc comp", keys, " ")
  for (k = 1; k <= 5; ++k) if (!(keys[k] in col)) { print "scene_spread: no column " keys[k] " in " FILENAME > "/dev/stderr"; exit 2 }
  next
}
{
  n++
  for (k = 1; k <= 5; ++k) {
    v = $(col[keys[k]]); s[k] += v; q[k] += v * v
    if (n == 1 || v < lo[k]) lo[k] = v
    if (n == 1 || v > hi[k]) hi[k] = v
  }
}
END {
  if (n < 2) { print "scene_spread: fewer than 2 scenes in " FILENAME > "/dev/stderr"; exit 2 }
  printf "| %s scenes | Abs Rel | δ<1.25 (%%) | AUC@30 | Acc (m) | Comp (m) |\n|---|---|---|---|---|---|\n", (label == "" ? "" : label ", ") n
  scale[2] = 100
  for (r = 1; r <= 2; ++r) {
    printf "| %s |", (r == 1 ? "mean ± sd" : "min – max")
    for (k = 1; k <= 5; ++k) {
      f = (k == 2 ? 100 : 1); m = s[k] / n; sd = sqrt((q[k] - n * m * m) / (n - 1) > 0 ? (q[k] - n * m * m) / (n - 1) : 0)
      if (r == 1) printf " %.3g ± %.2g |", m * f, sd * f
      else printf " %.3g – %.3g |", lo[k] * f, hi[k] * f
    }
    printf "\n"
  }
}' "$1"
