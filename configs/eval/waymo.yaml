# Benchmark: Waymo Open v1 validation, 5 cameras, 10 Hz → 2 Hz (DVGT's protocol, reference/related_work.md §3.6).
# The data: trig_prepare --dataset waymo --root <native> --output <data-root>/prepared/waymo --split val
# Scenes: the split list datasets/waymo/splits/val.txt (one scene name per line).
eval:
  benchmark: waymo
  type: prepared
  root: prepared/waymo            # under --data-root
  split: datasets/waymo/splits/val.txt
  clip_frames: 16              # non-overlapping clips, all cameras
  frame_stride: 1              # the prepared scenes are at 2 Hz
  cameras: []
  align: none                  # sim3 for relative-scale baselines
  min_depth: 1.0               # metres
  max_ray_depth: 100.0         # metres, ego ray depth
  min_pose_pixels: 100
  auc_thresholds: [5, 10, 15, 30]
  resize: {width: 518, height: 350, patch_size: 14, pad_value: 1.0}
