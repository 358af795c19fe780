# The learning recipe (scripts/learn_synthetic.sh; docs/learning.md): the `tiny` TRIG model (decoupled
# prior, Traj + Rig blocks, camera + DPT heads) trained from scratch on trig_synth scenes on CPU within
# 15 minutes of a 2-core machine, then scored on held-out scenes (other seeds) by trig_eval at this
# resolution and clip length, metric, without alignment.
#
# What differs from synthetic_tiny.yaml, and why:
#  - model.prior.scale: rig. The clip scale of DESIGN §4.3 (mean distance of all views from the
#    reference) grows with clip length and ego speed, so the normalised depth the heads learn on
#    2-frame clips (s ≈ 2–2.6 m) is not what a 16-frame evaluation clip asks for (s ≈ 6 m): the
#    earlier Abs Rel 0.89 was that factor. The rig scale (frame 0's camera baselines) is a property of
#    the vehicle only (docs/learning.md).
#  - more scenes (the script renders 8 × 12 frames) and more steps, with OneCycle as the paper.
_base_: [synthetic_tiny.yaml]
model:
  prior: {scale: rig}         # (as synthetic_tiny.yaml; restated because the recipe depends on it)
data:
  clip: {frames: 2, frame_stride: 1}
  resize: {width: 224, height: 126}
val_data:
  clip: {frames: 2, frame_stride: 1}
  resize: {width: 224, height: 126}
train:
  steps: 450
  log_every: 10
  val_every: 150
  val_clips: 6
  checkpoint_every: 150
  keep_checkpoints: 1
  optim: {lr: 1.0e-3}
