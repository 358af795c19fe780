data:
  seed: 1
  datasets:
    - {type: nuscenes, root: /data/nuscenes, split: val.txt, weight: 2.0, max_scenes: 3}
    - type: kitti
      root: /data/kitti
      weight: 1.0
  clip: {frames: 4, frame_stride: 1, clip_stride: 0, cameras: [CAM_FRONT]}
  resize: {width: 518, height: 294}
  jitter: {probability: 0.5, brightness: 0.3}
  loader: {workers: 2, prefetch: 4, skip_bad_samples: true}
