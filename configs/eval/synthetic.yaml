# Benchmark on trig_synth scenes (the embedded default; no download): scripts/demo.sh writes them to
# demo_out/synthetic. All scenes, no split list.
eval:
  benchmark: synthetic
  type: prepared
  root: synthetic              # under --data-root (e.g. --data-root demo_out)
  split: ""
  clip_frames: 16
  align: none
  resize: {width: 518, height: 294}
