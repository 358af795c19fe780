# Miniature ablation: VGGT's pose loss on every view instead of L_traj + L_rig.
_base_: ../synthetic_learn.yaml
train: {loss: {pose: vggt}}
