#!/usr/bin/env python3
"""Load a trig_export TorchScript file in Python's torch.jit.load, run it on seeded random images and
torch.save the inputs and outputs, so the C++ test can compare them with the native model.

    run_torchscript.py MODULE.pt VIEWS HEIGHT WIDTH OUT.pt
Exit code 77 when PyTorch is not installed (the test then skips).
"""
import sys

try:
    import torch
except ImportError:
    print("PyTorch is not installed (Debian: python3-torch)")
    sys.exit(77)

module_path, views, height, width, out_path = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
module = torch.jit.load(module_path)
torch.manual_seed(0)
images = torch.rand(1, views, 3, height, width)
outputs = module(images)
names = ["pose_enc", "depth", "depth_conf", "world_points", "world_points_conf", "scale"]
assert len(outputs) == len(names), f"expected {len(names)} outputs, got {len(outputs)}"
result = {"images": images}
result.update({name: out.detach() for name, out in zip(names, outputs)})
torch.save(result, out_path)
print(f"ran {module_path} in PyTorch {torch.__version__}: " + ", ".join(f"{n} {tuple(t.shape)}" for n, t in result.items()))
