#!/usr/bin/env python3
"""Figures of the miniature ablation (docs/learning.md), from what scripts/ablate_synthetic.sh wrote.

  python3 scripts/ablation_figures.py OUT [--variant trig] [--docs docs/figures]

Writes OUT/loss_curves.png (training loss of every variant, log scale, trailing mean of 10 steps) and
OUT/qualitative_<variant>.png: for the first held-out clip, every camera of its first frame as input
image, ground-truth depth and predicted depth (same colour scale, metres), and a top-down view (x
right, z forward, in the clip's reference camera) of the ground-truth points (grey) and the predicted
points (red) of all its views. Needs numpy and Pillow only.
"""
import argparse
import csv
import json
import os
import shutil
import struct
import sys

import numpy as np
from PIL import Image, ImageDraw

COLOURS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14), (140, 86, 75),
           (227, 119, 194), (127, 127, 127)]


def read_safetensors(path):
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
        data = f.read()
    dtypes = {"F32": np.float32, "F64": np.float64, "I64": np.int64, "I32": np.int32}
    out = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        a, b = info["data_offsets"]
        out[name] = np.frombuffer(data[a:b], dtype=dtypes[info["dtype"]]).reshape(info["shape"])
    return out


def colour_depth(depth, vmax):
    """Depth (m) to RGB: near = yellow, far = dark blue; invalid (<= 0) black."""
    anchors = np.array([[252, 230, 36], [94, 201, 97], [33, 144, 140], [59, 82, 139], [68, 1, 84]], np.float32)
    t = np.clip(depth / vmax, 0, 1) * (len(anchors) - 1)
    i = np.minimum(t.astype(int), len(anchors) - 2)
    f = (t - i)[..., None]
    rgb = anchors[i] * (1 - f) + anchors[i + 1] * f
    rgb[depth <= 0] = 0
    return rgb.astype(np.uint8)


def loss_plot(out_dir):
    rows = list(csv.DictReader(open(os.path.join(out_dir, "loss_curves.csv"))))
    series = {}
    for r in rows:
        try:
            series.setdefault(r["variant"], []).append((int(r["step"]), float(r["loss"])))
        except ValueError:
            continue
    w, h, left, right, top, bottom = 900, 560, 80, 180, 40, 60
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    smooth = {}
    for name, pts in series.items():
        steps = np.array([p[0] for p in pts], float)
        loss = np.array([p[1] for p in pts], float)
        ok = np.isfinite(loss) & (loss > 0)
        steps, loss = steps[ok], loss[ok]
        k = 10
        mean = np.array([loss[max(0, i - k + 1): i + 1].mean() for i in range(len(loss))])
        smooth[name] = (steps, mean)
    all_steps = np.concatenate([s for s, _ in smooth.values()])
    all_loss = np.concatenate([m for _, m in smooth.values()])
    x0, x1 = all_steps.min(), all_steps.max()
    y0, y1 = np.floor(np.log10(all_loss.min()) * 4) / 4, np.ceil(np.log10(all_loss.max()) * 4) / 4
    px = lambda x: left + (x - x0) / max(x1 - x0, 1) * (w - left - right)
    py = lambda y: top + (y1 - np.log10(y)) / max(y1 - y0, 1e-9) * (h - top - bottom)
    for e in np.arange(y0, y1 + 1e-9, 0.25):
        y = top + (y1 - e) / (y1 - y0) * (h - top - bottom)
        d.line([(left, y), (w - right, y)], fill=(230, 230, 230))
        d.text((8, y - 6), f"{10 ** e:.3g}", fill="black")
    for s in np.linspace(x0, x1, 6):
        d.line([(px(s), top), (px(s), h - bottom)], fill=(230, 230, 230))
        d.text((px(s) - 10, h - bottom + 6), f"{int(s)}", fill="black")
    d.rectangle([left, top, w - right, h - bottom], outline="black")
    for i, (name, (steps, mean)) in enumerate(smooth.items()):
        c = COLOURS[i % len(COLOURS)]
        d.line([(px(a), py(b)) for a, b in zip(steps, mean)], fill=c, width=2)
        d.rectangle([w - right + 12, top + 18 * i + 4, w - right + 28, top + 18 * i + 14], fill=c)
        d.text((w - right + 34, top + 18 * i + 2), name, fill="black")
    d.text((left, 12), "training loss (trailing mean of 10 steps, log scale)", fill="black")
    d.text(((w - right + left) // 2 - 15, h - 25), "step", fill="black")
    path = os.path.join(out_dir, "loss_curves.png")
    img.save(path)
    return path


def qualitative(out_dir, variant):
    pred_root = os.path.join(out_dir, variant, "predictions")
    scene_name = sorted(os.listdir(pred_root))[0]
    pred = read_safetensors(os.path.join(pred_root, scene_name, "clip_0.safetensors"))
    scene_dir = os.path.join(out_dir, "heldout", "synthetic", scene_name)
    scene = json.load(open(os.path.join(scene_dir, "scene.json")))
    frames = [int(f) for f in pred["frame_index"]]
    depth_pred, points_pred = pred["depth"], pred["points"]  # (T,C,h,w), (T,C,h,w,3)
    t_count, c_count, h, w = depth_pred.shape
    cams = scene["cameras"]

    def world_from_cam(t, c):
        return np.array(scene["frames"][t]["world_from_ego"]) @ np.array(cams[c]["ego_from_cam"])

    ref_from_world = np.linalg.inv(world_from_cam(frames[0], 0))
    tiles, gt_points = [], []
    vmax = 40.0
    for c in range(c_count):
        f = scene["frames"][frames[0]]
        rgb = np.array(Image.open(os.path.join(scene_dir, f["images"][c])).convert("RGB").resize((w, h), Image.BICUBIC))
        gt = np.array(Image.open(os.path.join(scene_dir, f["depth"][c]))).astype(np.float32) / 256.0
        gt_small = np.array(Image.fromarray(gt).resize((w, h), Image.NEAREST))
        tiles.append([rgb, colour_depth(gt_small, vmax), colour_depth(depth_pred[0, c], vmax)])
    for ti, t in enumerate(frames):
        for c in range(c_count):
            gt = np.array(Image.open(os.path.join(scene_dir, scene["frames"][t]["depth"][c]))).astype(np.float32) / 256.0
            k = np.array(cams[c]["K"])
            v, u = np.nonzero(gt > 0)
            sel = slice(None, None, 7)
            u, v, z = u[sel], v[sel], gt[v[sel], u[sel]]
            x = (u + 0.5 - k[0, 2]) / k[0, 0] * z
            y = (v + 0.5 - k[1, 2]) / k[1, 1] * z
            p = np.stack([x, y, z, np.ones_like(z)], 1) @ (ref_from_world @ world_from_cam(t, c)).T
            gt_points.append(p[:, :3])
    gt_points = np.concatenate(gt_points)
    pp = points_pred.reshape(-1, 3)[::5]
    # Layout: one row per camera (image | GT depth | predicted depth), then the top-down view.
    pad, side = 4, 520
    grid_w = 3 * w + 4 * pad
    canvas = Image.new("RGB", (grid_w + side + pad, max(c_count * (h + pad) + pad + 20, side + 20)), "white")
    d = ImageDraw.Draw(canvas)
    for j, title in enumerate(["input", "ground-truth depth", f"predicted depth ({variant})"]):
        d.text((pad + j * (w + pad), 4), title, fill="black")
    for c, row in enumerate(tiles):
        for j, tile in enumerate(row):
            canvas.paste(Image.fromarray(tile), (pad + j * (w + pad), 20 + pad + c * (h + pad)))
    span = 40.0
    ox, oy = grid_w, 20
    d.rectangle([ox, oy, ox + side - 1, oy + side - 1], outline="black")
    to_px = lambda x, z: (ox + (x + span) / (2 * span) * side, oy + (span - z) / (2 * span) * side)
    for pts, colour in ((gt_points, (150, 150, 150)), (pp, (214, 39, 40))):
        keep = (np.abs(pts[:, 0]) < span) & (np.abs(pts[:, 2]) < span)
        for x, z in pts[keep][:, [0, 2]]:
            a, b = to_px(x, z)
            d.point((a, b), fill=colour)
    d.text((ox + 4, oy + 4), f"top-down, ±{span:.0f} m: ground truth (grey), {variant} (red)", fill="black")
    path = os.path.join(out_dir, f"qualitative_{variant}.png")
    canvas.save(path)
    return path


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out")
    ap.add_argument("--variant", default="trig")
    ap.add_argument("--docs", help="also copy the figures into this folder")
    args = ap.parse_args()
    written = [loss_plot(args.out)]
    if os.path.isdir(os.path.join(args.out, args.variant, "predictions")):
        written.append(qualitative(args.out, args.variant))
    else:
        print(f"no {args.variant}/predictions in {args.out}: qualitative figure skipped", file=sys.stderr)
    for p in written:
        print(p)
        if args.docs:
            os.makedirs(args.docs, exist_ok=True)
            shutil.copy(p, args.docs)


if __name__ == "__main__":
    main()
