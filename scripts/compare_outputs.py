#!/usr/bin/env python3
"""Compare the model outputs in two .safetensors files (reference first) with Python's torch only.

    compare_outputs.py REFERENCE.safetensors CANDIDATE.safetensors MAX_RELATIVE_ERROR

For each output both files hold (pose_enc, depth, depth_conf, world_points, world_points_conf), prints
the largest absolute difference divided by the reference's largest magnitude, and exits 1 when any
exceeds MAX_RELATIVE_ERROR. scripts/gpu_check.sh uses it on a machine without the `safetensors` package.
"""
import json
import struct
import sys

import torch

DTYPES = {"F64": torch.float64, "F32": torch.float32, "F16": torch.float16, "BF16": torch.bfloat16,
          "I64": torch.int64, "I32": torch.int32, "U8": torch.uint8, "BOOL": torch.bool}
KEYS = ["pose_enc", "depth", "depth_conf", "world_points", "world_points_conf"]


def load(path):
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + n])
    body = memoryview(data)[8 + n:]
    tensors = {}
    for name, meta in header.items():
        if name == "__metadata__":
            continue
        begin, end = meta["data_offsets"]
        t = torch.frombuffer(bytearray(body[begin:end]), dtype=DTYPES[meta["dtype"]]) if end > begin else torch.empty(0)
        tensors[name] = t.reshape(meta["shape"])
    return tensors


def main():
    ref, cand, bound = load(sys.argv[1]), load(sys.argv[2]), float(sys.argv[3])
    worst = 0.0
    compared = 0
    for key in KEYS:
        if key not in ref or key not in cand:
            continue
        r, c = ref[key].double(), cand[key].double()
        if r.shape != c.shape:
            print(f"{key}: shape {tuple(c.shape)} != reference {tuple(r.shape)}")
            return 1
        rel = ((c - r).abs().max() / r.abs().max().clamp_min(1e-12)).item()
        worst = max(worst, rel)
        compared += 1
        print(f"{key:18s} max |diff| / max |ref| = {rel:.3e}")
    if compared == 0:
        print("no common outputs to compare")
        return 1
    print(f"worst {worst:.3e} (bound {bound:.1e}): {'ok' if worst <= bound else 'FAILED'}")
    return 0 if worst <= bound else 1


if __name__ == "__main__":
    sys.exit(main())
