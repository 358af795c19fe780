# Ablation (paper, Tables "Ablation studies", "VGGT pose loss"): the paper recipe with VGGT's
# absolute pose-encoding L1 loss instead of the decoupled trajectory / rig relative pose loss.
_base_: paper_mix.yaml
train:
  loss: {pose: vggt}
