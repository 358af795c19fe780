model:
  name: tiny
  embed_dim: 64
  depth: 4
  num_heads: 2
  rig_layers: [0, 3]
  backbone: {depth: 2, num_heads: 2, frozen: true}
  camera_head: {trunk_depth: 1, num_heads: 2}
  dpt: {features: 32, out_channels: [16, 32, 64, 64], layers: [0, 1, 2, 3]}
