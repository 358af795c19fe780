# Paper ablation (§Ablation Studies, "Sparse Temporal–Spatial Attention"): schedule 'global_only'.
_base_: trig_large.yaml
model:
  name: trig_large_global_only
  schedule: global_only
