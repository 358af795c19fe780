# The causal fine-tune (scripts/train_causal.sh; docs/streaming.md "Causal TRIG"): the learning
# recipe's checkpoint (synthetic_learn.yaml, scripts/learn_synthetic.sh) trained on in the causal mode,
# so that the step path (trig_infer --stream --stream-mode causal) runs exactly what was trained.
#  - model.causal: K = 2 with the anchor. Clips of T = 5 = K + 3 timestamps, so that inside training
#    timestamp 4 no longer sees timestamp 1: the window's eviction is trained, not only its warm-up.
#  - model.prior.scale: rig (required in causal mode: the clip scale reads future views).
#  - model.prior.traj_dropout 0.3: a clip keeps the rig but loses the ego trajectory with this
#    probability, so the same weights run with the full prior and with the rig only (--prior rig).
#  - train.distill: off by default; TRIG_CAUSAL_DISTILL=1 makes the script set the init checkpoint as
#    the teacher (StreamVGGT's weights, camera ×20, depth ×20, points ×10). Measured here it hurts: the
#    recipe's teacher saw only 2-timestamp clips and is weaker than the student on these (docs/streaming.md).
#  - lr 5e-4 (a quarter of the recipe's peak: the weights start trained), 10 % warm-up as always.
_base_: [synthetic_learn.yaml]
model:
  causal: {enabled: true, window: 2, rig_scope: window, anchor: true}
  prior: {scale: rig, dropout: 0.0, traj_dropout: 0.3}
data:
  clip: {frames: 5, frame_stride: 1}
val_data:
  clip: {frames: 5, frame_stride: 1}
train:
  steps: 300
  log_every: 10
  val_every: 100
  val_clips: 4
  checkpoint_every: 100
  keep_checkpoints: 1
  optim: {lr: 5.0e-4}
  distill: {teacher: "", camera: 20.0, depth: 20.0, points: 10.0}
