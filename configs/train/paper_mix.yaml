# The paper's recipe (appendix "Training Details", Table "Training dataset statistics"):
# TRIG-L (DINOv2 ViT-L frozen, 24 Traj blocks, Rig blocks at {0,4,11,17,23}) on the five datasets
# mixed with weights 6/6/5/6/77, 518x294 inputs, 40K iterations, AdamW lr 1e-4, weight decay 0.05,
# betas (0.9, 0.95), no decay on biases and norms, OneCycle (cosine, 10 % warm-up, div factors 100),
# gradient clipping 1.0, bf16, ZeRO-1 on 64 GPUs.
#
# Not stated by the paper, chosen here (docs/design_notes.md, "Training"): the initial weights
# (VGGT-1B, mapped by trig_convert --from vggt), clips of 4 frames, one clip per GPU (global batch 64),
# and prior dropout 0.1. Prepare each dataset with trig_prepare into data/<name> first.
_base_: ../model/trig_large.yaml
model:
  prior: {type: decoupled, dropout: 0.1}
  checkpoint_activations: true   # as VGGT trains; the step is ~1.3x slower, memory far lower
data:
  seed: 0
  datasets:
    - {type: prepared, root: data/nuscenes, weight: 6}
    - {type: prepared, root: data/waymo, weight: 6}
    - {type: prepared, root: data/kitti, weight: 5}
    - {type: prepared, root: data/ddad, weight: 6}
    - {type: prepared, root: data/openscene, weight: 77}
  clip: {frames: 4, frame_stride: 1}
  resize: {width: 518, height: 294}
  jitter: {probability: 0.5, brightness: 0.3, contrast: 0.3, saturation: 0.3}
  loader: {workers: 8, prefetch: 8, skip_bad_samples: true}
train:
  steps: 40000
  batch_size: 64
  accumulation: 1
  seed: 0
  init: weights/vggt_1b.safetensors
  init_from: vggt
  log_every: 50
  val_every: 0
  checkpoint_every: 1000
  keep_checkpoints: 3
  bf16: true
  loss: {pose: decoupled}
  optim:
    lr: 1.0e-4
    weight_decay: 0.05
    beta1: 0.9
    beta2: 0.95
    schedule: one_cycle
    pct_start: 0.1
    div_factor: 100
    final_div_factor: 100
    anneal: cos
    clip_grad_norm: 1.0
  distributed: {zero1: true}
