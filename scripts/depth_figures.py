#!/usr/bin/env python3
"""Side-by-side depth figures of held-out views (docs/learning.md): image | ground truth | prediction
of each model, on the same views, so that a reader sees whether the depth follows the scene.

  python3 scripts/depth_figures.py --data-root R --pred LABEL=DIR [--pred LABEL=DIR ...] \
      [--views 4] [--camera 0] --output fig.png
  python3 scripts/depth_figures.py --data-root R --pred LABEL=DIR ... --scores   (no figure)

R is a trig_eval data root (R/synthetic/<scene>/scene.json); each DIR is a `trig_eval
--save-predictions` folder (DIR/<scene>/clip_0.safetensors). One row per view: the first `--views`
scenes (sorted) that every DIR predicted, clip 0, its first frame, each camera of `--camera`. Each
tile is titled with that view's Abs Rel, the footer gives each model's structure (below) over the
figure's views; all depth tiles share one colour scale (near yellow, far blue, no ground truth
black). Predictions of a camera subset (trig_eval's eval.cameras) need the same names in --cameras
(comma-separated, in that order). --scores prints, for each LABEL, the mean Abs Rel and
structure over every view of every predicted clip.

Structure beyond the layout: with the mean over the views of log depth removed at each pixel from both
the ground truth and the prediction (what a map that ignores the image, such as a smooth road layout,
can express), 1 − Σ(r_gt − r_pred)² / Σ r_gt² over valid pixels: 0 for the same map in every view,
1 for the ground truth. `--scores` takes the mean per camera over every view the folder predicted (a
model that learned each camera's average layout, but ignores the image, scores 0); the figure's footer
over its views (one camera). Trainer.TinyModelOverfitsOneClip computes it over its clip's views.
Needs numpy and Pillow only.
"""
import argparse
import json
import os
import sys

import numpy as np
from PIL import Image, ImageDraw

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ablation_figures import colour_depth, read_safetensors  # noqa: E402


CAMERAS = []  # --cameras: the scene camera names of the predicted views, in order (empty: all)


def scene_camera(scene, c):
    """The scene's camera index of the prediction's camera c."""
    if not CAMERAS:
        return c
    names = [cam["name"] for cam in scene["cameras"]]
    if CAMERAS[c] not in names:
        sys.exit(f"depth_figures: no camera {CAMERAS[c]} in {scene.get('scene', 'the scene')} ({', '.join(names)})")
    return names.index(CAMERAS[c])


def view(data_root, scene_name, pred, camera):
    scene_dir = os.path.join(data_root, "synthetic", scene_name)
    scene = json.load(open(os.path.join(scene_dir, "scene.json")))
    camera = scene_camera(scene, camera)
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


def structure(preds, gts, groups=None):
    """Structure beyond the layout of views preds, gts [N,h,w], the layout being the mean over the
    views of each group (e.g. camera index; one group when None). See the module docstring."""
    groups = np.zeros(len(gts), int) if groups is None else np.asarray(groups)
    num = den = 0.0
    for g in np.unique(groups):
        p, t = preds[groups == g], gts[groups == g]
        valid = t > 0
        n = np.maximum(valid.sum(0, keepdims=True), 1)

        def residual(d):
            lg = np.log(np.maximum(d, 1e-3)) * valid
            return (lg - lg.sum(0, keepdims=True) / n) * valid

        rg, rp = residual(t), residual(p)
        num += ((rg - rp) ** 2).sum()
        den += (rg ** 2).sum()
    return float(1 - num / max(den, 1e-12))


def scores(data_root, folder):
    """Mean Abs Rel and structure over every view of every clip in a predictions folder."""
    a, preds, gts, cams = [], [], [], []
    for scene_name in sorted(os.listdir(folder)):
        scene_dir = os.path.join(data_root, "synthetic", scene_name)
        if not os.path.isdir(scene_dir):
            continue
        scene = json.load(open(os.path.join(scene_dir, "scene.json")))
        for clip in sorted(os.listdir(os.path.join(folder, scene_name))):
            if not clip.endswith(".safetensors"):
                continue
            pred = read_safetensors(os.path.join(folder, scene_name, clip))
            depth = pred["depth"]
            h, w = depth.shape[2:4]
            for ti, t in enumerate(pred["frame_index"]):
                for c in range(depth.shape[1]):
                    sc = scene_camera(scene, c)
                    gt = np.array(Image.open(os.path.join(scene_dir, scene["frames"][int(t)]["depth"][sc]))).astype(np.float32) / 256.0
                    gt = np.array(Image.fromarray(gt).resize((w, h), Image.NEAREST))
                    a.append(abs_rel(depth[ti, c], gt))
                    preds.append(depth[ti, c])
                    gts.append(gt)
                    cams.append(c)
    return float(np.mean(a)), structure(np.stack(preds), np.stack(gts), cams), len(a)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-root", required=True)
    ap.add_argument("--pred", action="append", required=True, help="LABEL=DIR (repeatable)")
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--camera", default="0", help="indices into the predicted cameras, comma-separated: one row each")
    ap.add_argument("--cameras", default="", help="names of the predicted cameras, comma-separated (a subset)")
    ap.add_argument("--vmax", type=float, default=40.0, help="depth (m) at the far end of the colour scale")
    ap.add_argument("--output")
    ap.add_argument("--scores", action="store_true", help="print mean Abs Rel and structure per LABEL; no figure")
    args = ap.parse_args()
    if not args.scores and not args.output:
        ap.error("--output is required unless --scores")
    CAMERAS.extend([c for c in args.cameras.split(",") if c])
    preds = []
    for p in args.pred:
        label, sep, folder = p.partition("=")
        if not sep or not os.path.isdir(folder):
            sys.exit(f"depth_figures: --pred {p}: expected LABEL=DIR with an existing DIR")
        preds.append((label, folder))
    if args.scores:
        for label, folder in preds:
            a, st, n = scores(args.data_root, folder)
            print(f"{label}: {n} views, mean Abs Rel {a:.3f}, structure beyond the layout {st:.3f}")
        return
    common = sorted(set.intersection(*[set(os.listdir(d)) for _, d in preds]))
    scenes = [s for s in common if all(os.path.isfile(os.path.join(d, s, "clip_0.safetensors")) for _, d in preds)]
    if not scenes:
        sys.exit("depth_figures: no scene has clip_0.safetensors in every --pred folder")
    scenes = scenes[: args.views]
    rows, fig_gts, fig_preds = [], [], {label: [] for label, _ in preds}
    cameras = [int(c) for c in args.camera.split(",")]
    for s, camera in [(s, c) for s in scenes for c in cameras]:
        tiles = None
        for label, folder in preds:
            pred = read_safetensors(os.path.join(folder, s, "clip_0.safetensors"))
            if tiles is None:
                rgb, gt = view(args.data_root, s, pred, camera)
                tiles = [(rgb, f"{s}, camera {camera}"), (colour_depth(gt, args.vmax), "ground truth")]
                fig_gts.append(gt)
            d = pred["depth"][0, camera]
            fig_preds[label].append(d)
            tiles.append((colour_depth(d, args.vmax), f"{label}: Abs Rel {abs_rel(d, gt):.3f}"))
        rows.append(tiles)
    footer = ""
    if len(fig_gts) > 1:
        footer = "structure beyond the layout of these views: " + ", ".join(
            f"{label} {structure(np.stack(fig_preds[label]), np.stack(fig_gts)):.2f}" for label, _ in preds)
    h, w = rows[0][0][0].shape[:2]
    scale = max(1, 240 // w)  # small inputs are drawn larger (nearest), so structure stays visible
    tw, th, pad, title = w * scale, h * scale, 6, 14
    canvas = Image.new("RGB", (len(rows[0]) * (tw + pad) + pad, len(rows) * (th + title + pad) + pad + title), "white")
    d = ImageDraw.Draw(canvas)
    for r, tiles in enumerate(rows):
        y = pad + r * (th + title + pad)
        for c, (img, text) in enumerate(tiles):
            x = pad + c * (tw + pad)
            d.text((x, y), text, fill="black")
            canvas.paste(Image.fromarray(img).resize((tw, th), Image.NEAREST), (x, y + title))
    d.text((pad, len(rows) * (th + title + pad) + pad), footer, fill="black")
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    canvas.save(args.output)
    print(args.output)


if __name__ == "__main__":
    main()
