# Miniature ablation: no pose prior. The outputs are in normalised units, so this row is scored with
# Sim(3) alignment (scripts/ablate_synthetic.sh passes --align sim3).
_base_: ../synthetic_learn.yaml
# traj_dropout 0: no prior, nothing to drop (the recipe drops the trajectory half the time).
model: {name: tiny_no_prior, prior: {type: none, traj_dropout: 0.0}}
