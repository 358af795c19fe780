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
#  - more scenes (the script renders 8 × 12 frames at 336×196) and more steps, with OneCycle as the paper.
#  - 168×98 input (12×7 patches): a step costs 0.65 s against 1.38 s at 224×126 (trig_bench, same
#    machine), so 720 steps fit the 15 minutes where 450 did, with room for the machine's drift
#    (0.8–1.2 s per training step measured on the same 2 cores); without the point head (below) 1050.
#  - lr 2e-3, the OneCycle peak: at 900 steps held-out Abs Rel 0.186 with 1e-3, 0.164 with 2e-3, 0.168
#    with 3e-3 (whose Comp was worse); docs/learning.md.
_base_: [synthetic_tiny.yaml]
model:
  # scale: rig as synthetic_tiny.yaml (restated because the recipe depends on it). traj_dropout: half
  # the clips train with the rig only, so that one checkpoint serves --prior full and --prior rig: the
  # rig-only AUC@30 goes from 2 to 73 and the full-prior numbers stay within their spread
  # (docs/learning.md, "Rig only"). Drifting priors (train.prior_drift) are off: they cost the
  # full-prior Acc/Comp more than the spread.
  prior: {scale: rig, traj_dropout: 0.5}
  # No point head: every held-out number scores the points from the depth and the cameras
  # (eval.points: depth), which beat the point head's (Acc 1.16 against 1.73 m at 720 steps), and the
  # head is a third of a step (0.461 against 0.674 s). Its steps go to more depth steps: 1050 instead
  # of 720 in the same time, Abs Rel −0.009 ± 0.006, Comp −0.15 ± 0.08 m (7/8 scenes; docs/learning.md,
  # "No point head"). The paper's model keeps it (configs/model/); docs/design_notes.md says why here.
  dpt: {points: false}
data:
  clip: {frames: 2, frame_stride: 1}
  resize: {width: 168, height: 98}
val_data:
  clip: {frames: 2, frame_stride: 1}
  resize: {width: 168, height: 98}
train:
  # rotation_weight 1.0, not π³'s 0.1 (per radian): at 0.1 a 2° pose error costs a thousandth of a
  # one-unit translation error and the rotations stay ~2° off even where the prior gives them; with the
  # rig only, that heading error per timestamp is what bends a streamed track. At 1.0 (one run, 8
  # held-out scenes): Comp −0.12 ± 0.05 m, Abs Rel −0.011 ± 0.009, rig-only stream RPE 55 → 46 %
  # (docs/learning.md, "Rotation weight"; docs/design_notes.md).
  loss: {rotation_weight: 1.0, point_weight: 0.0}
  steps: 1050
  log_every: 10
  val_every: 240
  val_clips: 6
  checkpoint_every: 240
  keep_checkpoints: 1
  optim: {lr: 2.0e-3}
