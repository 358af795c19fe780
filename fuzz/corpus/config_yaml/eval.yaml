eval:
  benchmark: kitti
  type: prepared
  root: prepared/kitti
  clip_frames: 16
  frame_stride: 1
  cameras: []
  align: sim3
  min_depth: 1.0
  max_ray_depth: 100.0
  auc_thresholds: [5, 10, 15, 30]
  resize: {width: 518, height: 154, patch_size: 14}
