# Miniature ablation: the entangled OmniVGGT-style prior (one embedding of each view's full pose).
_base_: ../synthetic_learn.yaml
# traj_dropout 0: dropping only the trajectory needs the decoupled prior (the recipe drops it half the time).
model: {name: tiny_entangled_prior, prior: {type: entangled, traj_dropout: 0.0}}
