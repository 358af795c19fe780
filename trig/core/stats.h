#pragma once
// Order statistics of tensors, for any size.

#include <ATen/ATen.h>

namespace trig {

// The q-quantile of `values` (any shape, finite), linear interpolation as at::quantile, for any
// size: at::quantile refuses more than 2^24 elements (a 200-timestamp clip of 6 views at 168×98 has
// 19.8 M points), so larger inputs take the two order statistics from at::kthvalue.
double quantile_of(const at::Tensor& values, double q);

}  // namespace trig
