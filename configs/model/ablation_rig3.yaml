# Paper ablation (§Ablation Studies, "Sparse Temporal–Spatial Attention"): schedule 'rig3'.
_base_: trig_large.yaml
model:
  name: trig_large_rig3
  schedule: rig3
  rig_layers: [0, 11, 23]   # the 3-layer rig block
