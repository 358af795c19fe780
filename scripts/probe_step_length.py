#!/usr/bin/env python3
"""Does a checkpoint read the ego motion's length from the images? (docs/learning.md, "The step length")

From one drive (a scene folder with scene.json) it writes derived drives that show the same views at
other speeds: "still" (the first frame repeated: the ego stands), and strides 1, 2, 3 (every k-th
frame: k times the drive's step). Each is streamed with the rig only (`trig_infer --stream --prior
rig`, chunked, 2-timestamp segments) and camera 0's predicted step length is printed against the
true one. A model that reads the motion from the images predicts 0 m for "still" and a step that
grows with the stride; one that has learned an average predicts the same length for all four.

  .venv/bin/python scripts/probe_step_length.py RUN_DIR DRIVE_SCENE OUT [--frames 40] [--build build]

RUN_DIR holds config.yaml and checkpoint (scripts/learn_synthetic.sh's OUT). Needs numpy.
"""
import argparse
import json
import os
import subprocess
import sys

import numpy as np


def derived_scene(src, out, name, indices):
    """A scene folder whose frames are the source's `indices` (images and depth linked, not copied)."""
    scene = json.load(open(os.path.join(src, "scene.json")))
    folder = os.path.join(out, "drive", "probe-" + name)
    os.makedirs(folder, exist_ok=True)
    for sub in ("images", "depth"):
        link = os.path.join(folder, sub)
        if os.path.isdir(os.path.join(src, sub)) and not os.path.exists(link):
            os.symlink(os.path.abspath(os.path.join(src, sub)), link)
    t0 = scene["frames"][0]["timestamp_us"]
    step_us = (scene["frames"][1]["timestamp_us"] - t0) if len(scene["frames"]) > 1 else 500000
    frames = []
    for n, i in enumerate(indices):
        f = dict(scene["frames"][i])
        f["timestamp_us"] = t0 + n * step_us  # the same clock: a derived drive is faster, not longer
        frames.append(f)
    scene["frames"] = frames
    scene["scene"] = "probe-" + name
    with open(os.path.join(folder, "scene.json"), "w") as fh:
        json.dump(scene, fh)
    return folder


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("drive")
    p.add_argument("out")
    p.add_argument("--frames", type=int, default=40, help="timestamps per derived drive")
    p.add_argument("--build", default="build")
    a = p.parse_args()
    scene = json.load(open(os.path.join(a.drive, "scene.json")))
    n = len(scene["frames"])
    if n < 3 * (a.frames - 1) + 1:
        sys.exit("%s: %d frames, the stride-3 drive needs %d" % (a.drive, n, 3 * (a.frames - 1) + 1))
    cam0 = scene["cameras"][0]["name"]
    rows = []
    for name, indices in [("still", [0] * a.frames)] + [("stride%d" % k, list(range(0, k * a.frames, k))) for k in (1, 2, 3)]:
        folder = derived_scene(a.drive, a.out, name, indices)
        out = os.path.join(a.out, "stream_" + name)
        cmd = [os.path.join(a.build, "tools", "trig_infer"), "--threads", "2", "--log-level", "warn",
               "--config", os.path.join(a.run, "config.yaml"), "--checkpoint", os.path.join(a.run, "checkpoint"),
               "--scene", folder, "--output", out, "--stream", "--segment", "2", "--overlap", "1", "--prior", "rig"]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            sys.exit("trig_infer failed on %s:\n%s" % (name, r.stderr[-2000:]))
        tum = np.loadtxt(os.path.join(out, "probe-" + name, "trajectory_%s.tum" % cam0))
        pred = np.linalg.norm(np.diff(tum[:, 1:4], axis=0), axis=1)
        ego = np.array([np.array(scene["frames"][i]["world_from_ego"])[:3, 3] for i in indices])
        true = np.linalg.norm(np.diff(ego, axis=0), axis=1)
        rows.append((name, true.mean(), pred.mean(), pred.std(), pred.min(), pred.max()))
    print("| drive | true step (m) | predicted step (m), mean ± sd | min – max |")
    print("|---|---|---|---|")
    for name, t, m, s, lo, hi in rows:
        print("| %s | %.2f | %.2f ± %.2f | %.2f – %.2f |" % (name, t, m, s, lo, hi))
    # A least-squares line through the four: slope 1 and intercept 0 read the motion; slope 0 does not.
    t = np.array([r[1] for r in rows])
    m = np.array([r[2] for r in rows])
    slope, intercept = np.polyfit(t, m, 1)
    print("\npredicted = %.3f × true + %.2f m (a model that reads the motion: 1 × true + 0)" % (slope, intercept))


if __name__ == "__main__":
    main()
