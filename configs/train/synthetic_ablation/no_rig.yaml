# Miniature ablation: no rig blocks (frame -> temporal at every layer).
_base_: ../synthetic_learn.yaml
model: {name: tiny_no_rig, schedule: no_rig}
