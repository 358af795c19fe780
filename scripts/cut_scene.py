#!/usr/bin/env python3
"""A prepared scene cut to its first N frames (scene.json rewritten, images/ and depth/ linked):
   python3 scripts/cut_scene.py SRC DST N   (the benchmarks' one batch clip of N timestamps)."""
import json
import os
import sys

src, dst, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
os.makedirs(dst, exist_ok=True)
scene = json.load(open(os.path.join(src, "scene.json")))
scene["frames"] = scene["frames"][:n]
for k in ("images", "depth"):
    if not os.path.exists(os.path.join(dst, k)):
        os.symlink(os.path.abspath(os.path.join(src, k)), os.path.join(dst, k))
json.dump(scene, open(os.path.join(dst, "scene.json"), "w"))
