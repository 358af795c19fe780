# The long learning recipe (`bash scripts/learn_synthetic.sh --long OUT`, docs/learning.md): the
# 15-minute recipe's model, input and losses for 3000 steps (about 35–51 minutes of a 2-core CPU) on 64
# training scenes × 12 frames (trig_synth seed 100, scenes 0–63: 768 frames instead of 96), so that
# each scene is seen about as often as in the short recipe while the steps grow 4×. OneCycle over the
# 3000 steps, peak lr 2e-3 as the short recipe (its 10 % warm-up is then 300 steps).
_base_: [synthetic_learn.yaml]
train:
  steps: 3000
  val_every: 500
  checkpoint_every: 500
  keep_checkpoints: 2
