# Paper ablation (§Ablation Studies, "Sparse Temporal–Spatial Attention"): schedule 'no_rig'.
_base_: trig_large.yaml
model:
  name: trig_large_no_rig
  schedule: no_rig
