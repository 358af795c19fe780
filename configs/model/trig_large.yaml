# TRIG as in the paper (appendix "Model Architecture"): a frozen DINOv2 ViT-L/14 with 4 registers,
# a 24-layer STSA aggregator at D = 1024 with 16 heads, Traj blocks (frame → temporal) at every layer
# and Rig blocks (frame → global) at layers {0, 4, 11, 17, 23}, the decoupled trajectory/rig prior,
# VGGT's camera head and DPT heads reading layers [4, 11, 17, 23].
model:
  name: trig_large
  img_size: 518          # DINOv2 pos_embed grid 37×37
  patch_size: 14
  embed_dim: 1024
  depth: 24
  num_heads: 16
  mlp_ratio: 4.0
  num_register_tokens: 4
  qk_norm: true
  rope_frequency: 100.0  # VGGT's 2-D RoPE base
  init_values: 0.01      # LayerScale init of the aggregator blocks
  schedule: trig
  rig_layers: [0, 4, 11, 17, 23]
  backbone: {depth: 24, num_heads: 16, mlp_ratio: 4.0, num_register_tokens: 4, frozen: true}
  camera_head: {enabled: true, trunk_depth: 4, num_heads: 16, mlp_ratio: 4.0, iterations: 4}
  dpt: {depth: true, points: true, features: 256, out_channels: [256, 512, 1024, 1024], layers: [4, 11, 17, 23], frames_chunk_size: 8}
  prior: {type: decoupled, dropout: 0.0, traj_dropout: 0.0}
  # The causal mode (docs/streaming.md): a timestamp sees the anchor (first) timestamp, the last
  # `window` timestamps and itself; off for the paper's batch model.
  causal: {enabled: false, window: 8, rig_scope: window, anchor: true}
