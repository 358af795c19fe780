#!/usr/bin/env python3
"""The official VGGT Python classes at the sizes of `trig_bench forward --parts`, timed the same way.

Builds the official Aggregator (its DINOv2 patch embedding cut to the backbone depth), CameraHead and
the two DPTHeads at a config's sizes, runs VGGT.forward's sequence of calls on random images, and
prints one `case=part` line per part in trig_bench's format (dino, aggregator, camera_head, depth_head,
point_head, backward, total). With --backward it is a training step: the same loss as trig_bench on
every output, backward, DINO frozen as in TRIG. The official aggregator recomputes its blocks in the
backward pass while in train mode; --no-recompute turns that off (the aggregator module is put in
eval mode; it has no dropout, so only the recomputation changes).

  python3 scripts/bench_official.py --vggt PATH/TO/vggt-checkout --preset medium --views 6 --height 294 --width 518
  python3 scripts/bench_official.py --vggt ... --preset tiny --views 12 --height 126 --width 224 --backward

PATH/TO/vggt-checkout is a folder holding the official `vggt/` package (github.com/facebookresearch/vggt).
On PyTorch < 2.0 (no F.scaled_dot_product_attention) the attention layers use their own math path
(fused_attn = False), the official code's fallback.
"""
import argparse
import sys
import time

import torch
import torch.nn.functional as F

PRESETS = {
    # configs/model/vggt_1b.yaml with embed 384, 8 layers, DINO depth 4 (scripts/bench_parts.sh)
    "medium": dict(embed_dim=384, depth=8, num_heads=6, dino="dinov2_vits14_reg", dino_dim=384, dino_depth=4,
                   dino_heads=6, trunk_depth=4, camera_heads=16, features=256, out_channels=[256, 512, 1024, 1024],
                   layers=[1, 3, 5, 7]),
    # configs/model/tiny.yaml
    "tiny": dict(embed_dim=64, depth=4, num_heads=2, dino=None, dino_dim=64, dino_depth=2, dino_heads=2, trunk_depth=1,
                 camera_heads=2, features=32, out_channels=[16, 32, 64, 64], layers=[0, 1, 2, 3]),
}


def build(p, official):
    sys.path.insert(0, official)
    from vggt.models.aggregator import Aggregator
    from vggt.heads.camera_head import CameraHead
    from vggt.heads.dpt_head import DPTHead
    from vggt.layers.vision_transformer import DinoVisionTransformer, Block, MemEffAttention
    from functools import partial

    sizes = dict(img_size=518, patch_size=14, embed_dim=p["embed_dim"], depth=p["depth"], num_heads=p["num_heads"],
                 patch_embed=p["dino"] or "dinov2_vits14_reg")
    try:  # newer official versions keep only the layers the heads read
        agg = Aggregator(cached_layer_indices=tuple(p["layers"]), **sizes)
    except TypeError:
        agg = Aggregator(**sizes)
    if p["dino"] is None:
        # The same construction as Aggregator.__build_patch_embed__ at another width.
        agg.patch_embed = DinoVisionTransformer(
            img_size=518, patch_size=14, embed_dim=p["dino_dim"], depth=p["dino_depth"], num_heads=p["dino_heads"],
            mlp_ratio=4, block_fn=partial(Block, attn_class=MemEffAttention), num_register_tokens=4,
            interpolate_antialias=True, interpolate_offset=0.0, block_chunks=0, init_values=1.0)
    else:
        agg.patch_embed.blocks = agg.patch_embed.blocks[: p["dino_depth"]]
    agg.patch_embed.requires_grad_(False)  # TRIG keeps DINOv2 frozen
    d2 = 2 * p["embed_dim"]
    camera = CameraHead(dim_in=d2, trunk_depth=p["trunk_depth"], num_heads=p["camera_heads"])
    dpt = dict(dim_in=d2, features=p["features"], out_channels=p["out_channels"], intermediate_layer_idx=p["layers"])
    depth = DPTHead(output_dim=2, activation="exp", conf_activation="expp1", **dpt)
    point = DPTHead(output_dim=4, activation="inv_log", conf_activation="expp1", **dpt)
    model = torch.nn.ModuleDict(dict(aggregator=agg, camera_head=camera, depth_head=depth, point_head=point))
    if not hasattr(F, "scaled_dot_product_attention"):
        for m in model.modules():
            if hasattr(m, "fused_attn"):
                m.fused_attn = False
    return model


def resident_peak_mb():
    """The process's resident high-water mark (VmHWM), MB; 0 when unreadable."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def reset_resident_peak():
    """VmHWM back to the current resident size (Linux clear_refs "5"), as trig::model::PartProfiler."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


class PartTimer:
    """Exclusive wall time per part from forward hooks (dino is nested in the aggregator), and the
    process's resident peak inside each part (nested parts included), as trig_bench --parts."""

    def __init__(self, model):
        self.seconds, self.calls, self.open, self.peak = {}, {}, [], {}
        self.track_rss = reset_resident_peak() and resident_peak_mb() > 0
        parts = [("dino", model["aggregator"].patch_embed)] + [(n, model[n]) for n in
                                                               ("aggregator", "camera_head", "depth_head", "point_head")]
        for name, module in parts:
            module.register_forward_pre_hook(lambda m, i, n=name: self.enter(n))
            module.register_forward_hook(lambda m, i, o, n=name: self.exit())

    def enter(self, name):
        now = time.perf_counter()
        if self.open:
            outer = self.open[-1]
            self.seconds[outer[0]] = self.seconds.get(outer[0], 0.0) + now - outer[1]
            if self.track_rss:
                outer[2] = max(outer[2], resident_peak_mb())
        self.calls[name] = self.calls.get(name, 0) + 1
        if self.track_rss:
            reset_resident_peak()
        self.open.append([name, now, 0.0])

    def exit(self):
        now = time.perf_counter()
        name, start, peak = self.open.pop()
        self.seconds[name] = self.seconds.get(name, 0.0) + now - start
        if self.track_rss:
            peak = max(peak, resident_peak_mb())
            self.peak[name] = max(self.peak.get(name, 0.0), peak)
        if self.open:
            self.open[-1][1] = now
            self.open[-1][2] = max(self.open[-1][2], peak)

    def reset(self):
        self.seconds.clear()
        self.calls.clear()
        self.peak.clear()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vggt", required=True, help="folder holding the official vggt/ package")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="medium")
    ap.add_argument("--views", type=int, default=6)
    ap.add_argument("--height", type=int, default=294)
    ap.add_argument("--width", type=int, default=518)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=1, help="timed repetitions after one warm-up")
    ap.add_argument("--backward", action="store_true", help="a training step: forward + backward")
    ap.add_argument("--no-recompute", action="store_true", help="--backward: no block recomputation in the aggregator")
    ap.add_argument("--ops", action="store_true",
                    help="--backward: after the timed steps, one more backward under torch.profiler; prints its 8 longest "
                         "autograd nodes (inclusive CPU time), as trig_bench --parts prints case=op part=backward")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = build(PRESETS[args.preset], args.vggt)
    model.train(args.backward)
    model["aggregator"].patch_embed.eval()
    if args.no_recompute:
        model["aggregator"].train(False)
    timer = PartTimer(model)
    images = torch.rand(1, args.views, 3, args.height, args.width)

    def forward_loss():
        """VGGT.forward's order; the loss touches every output, as trig_bench's."""
        tokens, start = model["aggregator"](images)
        pose = model["camera_head"](tokens)[-1]
        depth, depth_conf = model["depth_head"](tokens, images=images, patch_start_idx=start)
        points, points_conf = model["point_head"](tokens, images=images, patch_start_idx=start)
        return pose.abs().mean() + depth.mean() + depth_conf.mean() + points.abs().mean() + points_conf.mean()

    def step():
        with torch.set_grad_enabled(args.backward):
            loss = forward_loss()
            if args.backward:
                timer.enter("backward")
                loss.backward()
                timer.exit()

    t0 = time.perf_counter()
    step()
    first = time.perf_counter() - t0
    timer.reset()
    t0 = time.perf_counter()
    for _ in range(args.reps):
        step()
    mean = (time.perf_counter() - t0) / max(args.reps, 1) if args.reps > 0 else first
    reps = max(args.reps, 1)
    print(f"case=official_{'train_step' if args.backward else 'forward'} preset={args.preset} torch={torch.__version__} "
          f"views={args.views} size={args.height}x{args.width} threads={torch.get_num_threads()} "
          f"recompute={int(args.backward and not args.no_recompute)} first_seconds={first:.2f} seconds={mean:.3f}")
    total = 0.0
    for name in ("dino", "aggregator", "camera_head", "depth_head", "point_head", "backward"):
        if name in timer.seconds:
            secs = timer.seconds[name] / reps
            total += secs
            print(f"case=official_part name={name} seconds={secs:.3f} calls={timer.calls[name] / reps:.0f} "
                  f"peak_rss_mb={timer.peak.get(name, 0.0):.0f}")
    print(f"case=official_part name=other seconds={mean - total:.3f}")
    print(f"case=official_part name=total seconds={mean:.3f}")
    if args.ops and args.backward:
        from torch.profiler import ProfilerActivity, profile
        loss = forward_loss()
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            loss.backward()
        nodes = [e for e in prof.key_averages() if e.key.startswith("autograd::engine::evaluate_function")]
        nodes.sort(key=lambda e: -e.cpu_time_total)
        for e in nodes[:8]:
            print(f"case=official_op part=backward name={e.key} seconds={e.cpu_time_total / 1e6:.3f} calls={e.count}")


if __name__ == "__main__":
    main()
