#!/usr/bin/env python3
"""Signed per-step errors of a streamed track (docs/streaming.md, "The rig-only step errors, signed"):

    python3 scripts/step_errors.py SCENE_DIR TRACK.tum [--camera 0]

SCENE_DIR is a prepared scene (scene.json with world_from_ego per frame and ego_from_cam per camera),
TRACK.tum the stream's trajectory of that camera (trig_infer --stream writes trajectory_<CAM>.tum,
world_from_cam, one line per timestamp in order). For each pair of consecutive timestamps it compares
the predicted motion of the camera with the true one: the yaw error (rotation about the camera's y
axis, degrees, predicted minus true) and the ratio of the step lengths. A bias shows as a mean far
from its spread; noise does not. Needs numpy.
"""
import argparse
import json
import sys

import numpy as np


def quaternion_matrix(x, y, z, w):
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def read_tum(path):
    poses = []
    with open(path) as f:
        for number, line in enumerate(f, 1):
            if not line.strip() or line.startswith("#"):
                continue
            fields = line.split()
            if len(fields) != 8:
                sys.exit(f"step_errors: {path}:{number}: expected 8 fields (t tx ty tz qx qy qz qw), got {len(fields)}")
            try:
                v = [float(x) for x in fields]
            except ValueError:
                sys.exit(f"step_errors: {path}:{number}: not a number in {line.strip()!r}")
            T = np.eye(4)
            T[:3, :3] = quaternion_matrix(*v[4:8])
            T[:3, 3] = v[1:4]
            poses.append(T)
    return poses


def read_scene(scene_dir, camera):
    path = f"{scene_dir}/scene.json"
    try:
        scene = json.load(open(path))
        ego_from_cam = np.array(scene["cameras"][camera]["ego_from_cam"], dtype=float)
        return [np.array(f["world_from_ego"], dtype=float) @ ego_from_cam for f in scene["frames"]]
    except (OSError, ValueError, KeyError, IndexError, TypeError) as e:
        sys.exit(f"step_errors: {path}: not a prepared scene with camera {camera} ({type(e).__name__}: {e})")


def yaw_degrees(T):  # rotation about the camera's y axis (x right, y down, z forward)
    return np.degrees(np.arctan2(T[0, 2], T[2, 2]))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scene")
    parser.add_argument("track")
    parser.add_argument("--camera", type=int, default=0, help="index of the track's camera in scene.json")
    args = parser.parse_args()
    truth, track = read_scene(args.scene, args.camera), read_tum(args.track)
    n = min(len(truth), len(track))
    if n < 2:
        sys.exit(f"step_errors: need >= 2 timestamps in both, got {len(truth)} and {len(track)}")
    yaw, ratio, lengths, turns = [], [], [], []
    for i in range(n - 1):
        g = np.linalg.inv(truth[i]) @ truth[i + 1]
        p = np.linalg.inv(track[i]) @ track[i + 1]
        yaw.append(yaw_degrees(p) - yaw_degrees(g))
        lengths.append(np.linalg.norm(g[:3, 3]))
        turns.append(yaw_degrees(g))
        ratio.append(np.linalg.norm(p[:3, 3]) / max(lengths[-1], 1e-9))
    yaw, ratio = np.array(yaw), np.array(ratio)
    print(f"{n - 1} steps; true step {np.mean(lengths):.2f} ± {np.std(lengths):.2f} m, turn {np.mean(turns):+.2f} ± {np.std(turns):.2f}°")
    print(f"yaw error per step: {yaw.mean():+.2f} ± {yaw.std():.2f}° (mean |error| {np.abs(yaw).mean():.2f}°)")
    print(f"step length, predicted / true: {ratio.mean():.2f} ± {ratio.std():.2f} (median {np.median(ratio):.3f})")


if __name__ == "__main__":
    main()
