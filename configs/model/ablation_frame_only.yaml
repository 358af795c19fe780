# Paper ablation (§Ablation Studies, "Sparse Temporal–Spatial Attention"): schedule 'frame_only'.
_base_: trig_large.yaml
model:
  name: trig_large_frame_only
  schedule: frame_only
