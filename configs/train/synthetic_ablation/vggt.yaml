# Miniature ablation: the VGGT schedule (frame then global attention at every layer), TRIG's prior and losses.
_base_: ../synthetic_learn.yaml
model: {name: tiny_vggt_schedule, schedule: vggt}
