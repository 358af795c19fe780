#pragma once
// Closed-form similarity alignment (Umeyama 1991): the s, R, t minimising Σ w_i‖dst_i − (s·R·src_i + t)‖²,
// and its robust form. Used for relative-scale baselines in evaluation (`--align sim3`), the stream's
// seams (trig/infer/stream.h) and in tests.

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

// A confidence-weighted Sim(3) (or SE(3)) fit dst ≈ s·R·src + t, re-weighted robustly: each round
// refits with weights w_i·ρ(r_i), r_i = ‖dst_i − (s·R·src_i + t)‖ and ρ Tukey's biweight with
// c = 4.685·σ̂. σ̂ is the per-axis noise scale read off the residual norms: for isotropic Gaussian
// noise of σ per axis, r/σ follows a χ distribution with 3 degrees of freedom, whose median is
// √(χ²₃ median) = √2.3660 = 1.5382, so σ̂ = median(r) / 1.5382 (floored at 1e-9 of the points' spread).
// Gross outliers end with weight 0, inliers with weights near 1 (mean ≈ 0.8 under Gaussian noise), and
// exact inliers are fitted exactly. Throws trig::Error (context "alignment") for fewer than 3 finite,
// weighted pairs or a degenerate (zero-variance) source.
struct RobustAlignment {
  Sim3 transform;
  int64_t inliers = 0;  // points with a non-zero weight in the final fit
  double rms = 0;       // RMS residual of the final fit, weighted by the weights it was fitted with, dst units
  at::Tensor robust_weights;  // [N] float64: ρ(r_i) of the final fit, in [0, 1] (0 where not used)
};
RobustAlignment robust_sim3(const at::Tensor& src, const at::Tensor& dst, const at::Tensor& weights, int64_t iterations,
                            bool with_scale = true);

}  // namespace trig::geometry
