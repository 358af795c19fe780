# The embedded default: trig_synth scenes (scripts/demo.sh writes them to demo_out/synthetic).
data:
  seed: 0
  datasets:
    - {type: prepared, root: demo_out/synthetic, weight: 1.0}
  clip: {frames: 4, frame_stride: 1, clip_stride: 0, cameras: []}
  resize: {width: 518, height: 294}
  jitter: {probability: 0.5, brightness: 0.3, contrast: 0.3, saturation: 0.3}
  loader: {workers: 2, prefetch: 4, skip_bad_samples: false}
