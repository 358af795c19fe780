"""FLOPs of the official VGGT DPTHead by convolution kind, counted from its own Conv2d / ConvTranspose2d
modules (forward hooks), at the sizes of scripts/bench_official.py. A cross-check of TRIG-cpp's count
(trig_bench forward --parts) and the share a Winograd 3x3 convolution could act on (docs/benchmarks.md).

    .venv/bin/python scripts/dpt_conv_flops.py --vggt /path/to/vggt [--preset medium] [--views 6]

It runs one view (FLOPs are linear in the views) and prints the totals for --views.
"""
import argparse
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_official  # noqa: E402  (the same model construction)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vggt", required=True, help="folder holding the official vggt/ package")
    ap.add_argument("--preset", choices=sorted(bench_official.PRESETS), default="medium")
    ap.add_argument("--views", type=int, default=6)
    ap.add_argument("--height", type=int, default=294)
    ap.add_argument("--width", type=int, default=518)
    args = ap.parse_args()
    torch.set_num_threads(1)
    p = bench_official.PRESETS[args.preset]
    head = bench_official.build(p, args.vggt)["depth_head"].eval()
    flops = {}

    def hook(module, inputs, output):
        x = inputs[0]
        if isinstance(module, torch.nn.ConvTranspose2d):  # every input pixel scatters the whole kernel
            key, n = "transposed", 2 * x.shape[0] * x.shape[2] * x.shape[3] * module.weight.numel()
        else:
            kh, kw = module.kernel_size
            key = f"{kh}x{kw} stride {module.stride[0]}"
            n = 2 * output.shape[0] * output.shape[2] * output.shape[3] * module.weight.numel()
        flops[key] = flops.get(key, 0) + n

    for m in head.modules():
        if isinstance(m, (torch.nn.Conv2d, torch.nn.ConvTranspose2d)):
            m.register_forward_hook(hook)
    patches = (args.height // 14) * (args.width // 14) + 5
    tokens = [torch.randn(1, 1, patches, 2 * p["embed_dim"]) for _ in range(p["depth"])]
    with torch.no_grad():
        head(tokens, images=torch.rand(1, 1, 3, args.height, args.width), patch_start_idx=5)
    total = sum(flops.values())
    for key, n in sorted(flops.items(), key=lambda kv: -kv[1]):
        print(f"{key}: {args.views * n / 1e9:.1f} GFLOP for {args.views} views ({100 * n / total:.1f} %)")
    print(f"convolutions in one DPT head: {args.views * total / 1e9:.1f} GFLOP for {args.views} views")


if __name__ == "__main__":
    main()
