# Miniature ablation: the entangled OmniVGGT-style prior (one embedding of each view's full pose).
_base_: ../synthetic_learn.yaml
model: {name: tiny_entangled_prior, prior: {type: entangled}}
