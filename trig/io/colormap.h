#pragma once
// Colourised depth for looking at results: [H,W] metres -> [3,H,W] uint8 RGB (turbo colormap on
// inverse depth between the 2nd and 98th percentile of the valid values; 0 = invalid is black).

#include <ATen/ATen.h>

namespace trig::io {
at::Tensor colorize_depth(const at::Tensor& depth);
}  // namespace trig::io
