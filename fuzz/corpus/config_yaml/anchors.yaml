defaults: &small {depth: 2, num_heads: 2}
model:
  backbone: *small
  init_values: .nan
train: {seed: -1, bf16: no, init: ~, plot: 'true'}
