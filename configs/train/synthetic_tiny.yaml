# The embedded default: the `tiny` model trained on trig_synth scenes on CPU in a few minutes
# (scripts/demo.sh renders demo_out/synthetic for training and demo_out/synthetic_val for validation).
# Small views (224x126, 16x9 patches) and 2-frame clips of all 6 cameras keep a step near a second on
# 2 cores; the recipe is otherwise the paper's (losses, AdamW, OneCycle), with a larger learning rate
# because the model starts from random weights.
_base_: [../model/tiny.yaml, ../data/synthetic.yaml]
model:
  backbone: {frozen: false}   # a random DINO cannot stay frozen; the paper freezes a pretrained one
  prior: {scale: rig}         # independent of clip length and speed (docs/learning.md)
data:
  clip: {frames: 2, frame_stride: 1}
  resize: {width: 224, height: 126}
val_data:
  seed: 0
  datasets:
    - {type: prepared, root: demo_out/synthetic_val, weight: 1.0}
  clip: {frames: 2, frame_stride: 1}
  resize: {width: 224, height: 126}
  loader: {workers: 1, prefetch: 2}
train:
  steps: 150
  batch_size: 1
  accumulation: 1
  seed: 0
  log_every: 10
  val_every: 50
  val_clips: 4
  checkpoint_every: 50
  keep_checkpoints: 2
  optim: {lr: 1.0e-3}
