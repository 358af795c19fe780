# Miniature ablation (scripts/ablate_synthetic.sh, docs/learning.md): TRIG in full, the learning recipe as is.
_base_: ../synthetic_learn.yaml
