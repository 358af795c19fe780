# The small VGGT of ../shared/golden/vggt_small/config.json in VGGT mode: embed 128, 4 layers, 2 heads,
# DINO depth 2, camera trunk depth 2 with 4 heads, DPT features 32, out_channels [24, 48, 96, 96] at
# layers [0, 1, 2, 3]. Its weights are the golden weights.safetensors.
_base_: vggt_1b.yaml
model:
  name: vggt_small_golden
  embed_dim: 128
  depth: 4
  num_heads: 2
  backbone: {depth: 2, num_heads: 2}
  camera_head: {trunk_depth: 2, num_heads: 0}
  dpt: {features: 32, out_channels: [24, 48, 96, 96], layers: [0, 1, 2, 3]}
