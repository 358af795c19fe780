# Miniature ablation: frame attention only (no temporal, rig or global blocks).
_base_: ../synthetic_learn.yaml
model: {name: tiny_frame_only, schedule: frame_only}
