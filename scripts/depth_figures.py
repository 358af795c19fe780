#!/usr/bin/env python3
"""Side-by-side depth figures of held-out views (docs/learning.md): image | ground truth | prediction
of each model, on the same views, so that a reader sees whether the depth follows the scene.

  python3 scripts/depth_figures.py --data-root R --pred LABEL=DIR [--pred LABEL=DIR ...] \
      [--views 4] [--camera 0] --output fig.png

R is a trig_eval data root (R/synthetic/<scene>/scene.json); each DIR is a `trig_eval
--save-predictions` folder (DIR/<scene>/clip_0.safetensors). One row per view: the first `--views`
scenes (sorted) that every DIR predicted, clip 0, its first frame, camera `--camera`. Each tile is
titled with that view's Abs Rel; all depth tiles share one colour scale (near yellow, far blue, no
ground truth black). Needs numpy and Pillow only.
"""
import argparse
import json
import os
import sys

import numpy as np
from PIL import Image, ImageDraw

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ablation_figures import colour_depth, read_safetensors  # noqa: E402


def view(data_root, scene_name, pred, camera):
    scene_dir = os.path.join(data_root, "synthetic", scene_name)
    scene = json.load(open(os.path.join(scene_dir, "scene.json")))
    t = int(pred["frame_index"][0])
    h, w = pred["depth"].shape[2:4]
    frame = scene["frames"][t]
    rgb = Image.open(os.path.join(scene_dir, frame["images"][camera])).convert("RGB")
    # trig_synth renders at the model's aspect, so a plain resize matches the evaluation input.
    rgb = np.array(rgb.resize((w, h), Image.BICUBIC))
    gt = np.array(Image.open(os.path.join(scene_dir, frame["depth"][camera]))).astype(np.float32) / 256.0
    gt = np.array(Image.fromarray(gt).resize((w, h), Image.NEAREST))
    return rgb, gt


def abs_rel(pred, gt):
    valid = gt > 0
    return float(np.mean(np.abs(pred[valid] - gt[valid]) / gt[valid])) if valid.any() else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-root", required=True)
    ap.add_argument("--pred", action="append", required=True, help="LABEL=DIR (repeatable)")
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--camera", type=int, default=0)
    ap.add_argument("--vmax", type=float, default=40.0, help="depth (m) at the far end of the colour scale")
    ap.add_argument("--output", required=True)
    args = ap.parse_args()
    preds = []
    for p in args.pred:
        label, sep, folder = p.partition("=")
        if not sep or not os.path.isdir(folder):
            sys.exit(f"depth_figures: --pred {p}: expected LABEL=DIR with an existing DIR")
        preds.append((label, folder))
    common = sorted(set.intersection(*[set(os.listdir(d)) for _, d in preds]))
    scenes = [s for s in common if all(os.path.isfile(os.path.join(d, s, "clip_0.safetensors")) for _, d in preds)]
    if not scenes:
        sys.exit("depth_figures: no scene has clip_0.safetensors in every --pred folder")
    scenes = scenes[: args.views]
    rows = []
    for s in scenes:
        tiles = None
        for label, folder in preds:
            pred = read_safetensors(os.path.join(folder, s, "clip_0.safetensors"))
            if tiles is None:
                rgb, gt = view(args.data_root, s, pred, args.camera)
                tiles = [(rgb, s), (colour_depth(gt, args.vmax), "ground truth")]
            d = pred["depth"][0, args.camera]
            tiles.append((colour_depth(d, args.vmax), f"{label}: Abs Rel {abs_rel(d, gt):.3f}"))
        rows.append(tiles)
    h, w = rows[0][0][0].shape[:2]
    scale = max(1, 240 // w)  # small inputs are drawn larger (nearest), so structure stays visible
    tw, th, pad, title = w * scale, h * scale, 6, 14
    canvas = Image.new("RGB", (len(rows[0]) * (tw + pad) + pad, len(rows) * (th + title + pad) + pad), "white")
    d = ImageDraw.Draw(canvas)
    for r, tiles in enumerate(rows):
        y = pad + r * (th + title + pad)
        for c, (img, text) in enumerate(tiles):
            x = pad + c * (tw + pad)
            d.text((x, y), text, fill="black")
            canvas.paste(Image.fromarray(img).resize((tw, th), Image.NEAREST), (x, y + title))
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    canvas.save(args.output)
    print(args.output)


if __name__ == "__main__":
    main()
