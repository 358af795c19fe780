#!/usr/bin/env python3
"""Paired differences of two trig_eval runs over the same held-out scenes (docs/learning.md, "Levers"):

    python3 scripts/paired_delta.py BASE/eval/scenes.csv LEVER/eval/scenes.csv [--label NAME]

For each metric: the lever's mean, the mean of (lever - base) over the scenes both runs scored, its
standard error (sd / sqrt(n)), and on how many scenes the lever was better (lower Abs Rel, Acc, Comp,
ego length error; higher delta and AUC). Prints one Markdown row per metric. Plain Python, no numpy.
"""
import argparse
import csv
import math
import sys

# (column, shown as, scale, higher is better)
METRICS = [
    ("abs_rel", "Abs Rel", 1.0, False),
    ("delta_1.25", "δ<1.25 (%)", 100.0, True),
    ("auc@30", "AUC@30", 1.0, True),
    ("acc", "Acc (m)", 1.0, False),
    ("comp", "Comp (m)", 1.0, False),
    ("ego_len_pct", "ego length error (%)", 1.0, False),
]


def read(path):
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        sys.exit(f"paired_delta: cannot read {path}: {e.strerror}")
    if not rows or "scene" not in rows[0]:
        sys.exit(f"paired_delta: {path} is not a trig_eval scenes.csv (no 'scene' column or no rows)")
    out = {}
    for i, row in enumerate(rows):
        values = {}
        for key, _, _, _ in METRICS:
            if key in row and row[key] != "":
                try:
                    values[key] = float(row[key])
                except ValueError:
                    sys.exit(f"paired_delta: {path} row {i + 2}: {key} is not a number: {row[key]!r}")
        out[row["scene"]] = values
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("base")
    parser.add_argument("lever")
    parser.add_argument("--label", default="")
    args = parser.parse_args()
    base, lever = read(args.base), read(args.lever)
    scenes = sorted(set(base) & set(lever))
    if len(scenes) < 2:
        sys.exit(f"paired_delta: {args.base} and {args.lever} share {len(scenes)} scene(s); need >= 2")
    print(f"| {args.label or args.lever} ({len(scenes)} scenes) | mean | Δ (paired) ± se | better on |")
    print("|---|---|---|---|")
    for key, name, scale, higher in METRICS:
        pairs = [(base[s][key], lever[s][key]) for s in scenes if key in base[s] and key in lever[s]]
        if len(pairs) < 2:
            continue
        n = len(pairs)
        diffs = [(b2 - b1) * scale for b1, b2 in pairs]
        mean = sum(diffs) / n
        sd = math.sqrt(sum((d - mean) ** 2 for d in diffs) / (n - 1))
        better = sum(1 for d in diffs if (d > 0 if higher else d < 0))
        lever_mean = sum(b2 for _, b2 in pairs) * scale / n
        print(f"| {name} | {lever_mean:.3f} | {mean:+.3f} ± {sd / math.sqrt(n):.3f} | {better}/{n} |")


if __name__ == "__main__":
    main()
