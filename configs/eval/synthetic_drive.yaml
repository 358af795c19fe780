# Whole-drive benchmark on trig_synth drives (docs/streaming.md): `trig_synth --frames 200` writes a
# 6-camera drive of 200 timestamps (~1.1 km); `trig_infer --stream` reconstructs it and
#   trig_eval --drive STREAM_OUT --benchmark synthetic_drive --data-root DATA
# scores every drive found in STREAM_OUT/<scene>/ against DATA/<root>/<scene>.
eval:
  benchmark: synthetic_drive
  type: prepared
  root: drive                  # under --data-root
  split: ""
drive:
  rpe_lengths: [25, 50, 100, 200]   # metres; KITTI uses 100..800 m on 1-5 km drives
  rpe_step: 1
  block_frames: 10                  # timestamps per Acc/Comp block
  voxel: 0.2                        # metres, GT points of a block
  crop_radius: 20.0                 # metres around a block's camera-0 track
  context_frames: 10                # GT views on either side of a block that may see its region
  min_depth: 1.0
  max_depth: 100.0
