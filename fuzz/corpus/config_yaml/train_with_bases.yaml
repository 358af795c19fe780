_base_: [../model/tiny.yaml, ../data/synthetic.yaml]
model:
  backbone: {frozen: false}
val_data:
  datasets:
    - {type: prepared, root: val, weight: 1.0}
  clip: {frames: 2, frame_stride: 1}
train:
  steps: 150
  batch_size: 1
  log_every: 10
  val_every: 50
  optim: {lr: 1.0e-3}
  distributed: {zero1: false, bucket_mb: 25, timeout_s: 300}
