# The long learning recipe (`bash scripts/learn_synthetic.sh --long OUT`, docs/learning.md): the
# 15-minute recipe's model, input and losses (no point head) for 5000 steps (about 40–47 minutes of a
# 2-core CPU at 0.47–0.56 s a step) on 64 training scenes × 12 frames (trig_synth seed 100, scenes
# 0–63: 768 frames instead of 96), so that the longer run does not memorise 8 worlds. OneCycle over
# the 5000 steps, peak lr 2e-3 as the short recipe (its 10 % warm-up is then 500 steps). The steps
# the point head's removal freed (a step 0.68× as long) went to 5000 steps instead of 3000.
_base_: [synthetic_learn.yaml]
train:
  steps: 5000
  val_every: 1000
  checkpoint_every: 1000
  keep_checkpoints: 2
