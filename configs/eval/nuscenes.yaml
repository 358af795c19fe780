# Benchmark: nuScenes v1.0 val, 6 cameras, keyframes at 2 Hz (DVGT's protocol, reference/related_work.md §3.6).
# The data: trig_prepare --dataset nuscenes --root <native> --output <data-root>/prepared/nuscenes --split val
# Scenes: the split list datasets/nuscenes/splits/val.txt (one scene name per line).
eval:
  benchmark: nuscenes
  type: prepared
  root: prepared/nuscenes            # under --data-root
  split: datasets/nuscenes/splits/val.txt
  clip_frames: 16              # non-overlapping clips, all cameras
  frame_stride: 1              # the prepared scenes are at 2 Hz
  cameras: []
  align: none                  # sim3 for relative-scale baselines
  min_depth: 1.0               # metres
  max_ray_depth: 100.0         # metres, ego ray depth
  min_pose_pixels: 100
  auc_thresholds: [5, 10, 15, 30]
  resize: {width: 518, height: 294, patch_size: 14, pad_value: 1.0}
