#pragma once
// Closed-form similarity alignment (Umeyama 1991): the s, R, t minimising Σ w_i‖dst_i − (s·R·src_i + t)‖².
// Used for relative-scale baselines in evaluation (`--align sim3`) and in tests.

#include <ATen/ATen.h>

namespace trig::geometry {

struct Sim3 {
  double scale = 1.0;
  at::Tensor rotation;     // [3,3] float64
  at::Tensor translation;  // [3] float64
  // s·R·p + t for points [...,3] (computed in float64, returned in the points' dtype).
  at::Tensor apply(const at::Tensor& points) const;
  at::Tensor matrix() const;  // [4,4] float64: [sR t; 0 1]
};

// src, dst [N,3]; weights [N] (>= 0; a bool mask works too) or undefined for all-ones.
// with_scale = false fixes s = 1 (a rigid fit). Throws c10::Error (TORCH_CHECK) for fewer than 3
// weighted points or a degenerate (zero-variance) source.
Sim3 umeyama_alignment(const at::Tensor& src, const at::Tensor& dst, const at::Tensor& weights = {},
                       bool with_scale = true);

}  // namespace trig::geometry
