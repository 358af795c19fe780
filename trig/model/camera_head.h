#pragma once
// VGGT's camera head (vggt.md §5): iterative refinement of the 9-d pose encoding absT_quaR_FoV
// [t_x, t_y, t_z, q_x, q_y, q_z, q_w, fov_h, fov_w] from the camera token of the last aggregator
// layer. State-dict keys equal the official `camera_head.*` keys.
//
// Shapes: tokens [B, S, P', dim_in] (camera token at index 0 of P'); camera tokens c [B, S, dim_in];
// pose encodings [B, S, 9]. The trunk attends across the S frames of each scene (sequence = S).

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <functional>
#include <vector>

#include "trig/model/layers.h"

namespace trig::model {

// Dimension of the absT_quaR_FoV pose encoding.
inline constexpr int64_t kPoseEncodingDim = 9;

// activate_pose with VGGT's camera-head settings: T linear, quaternion linear (not normalised),
// FoV relu. pose_enc [..., 9] -> [..., 9].
at::Tensor activate_pose_encoding(const at::Tensor& pose_enc);

struct CameraHeadOptions {
  int64_t dim_in = 2048;
  int64_t trunk_depth = 4;
  int64_t num_heads = 16;
  double mlp_ratio = 4.0;
  double init_values = 0.01;  // trunk LayerScale init
};

class CameraHeadImpl : public torch::nn::Module {
 public:
  explicit CameraHeadImpl(const CameraHeadOptions& options);

  // tokens: the last aggregator layer's output [B, S, P', dim_in] (camera token at index 0 of P').
  // Returns one activated pose encoding [B, S, 9] per iteration; the last one is the prediction.
  // band: the causal mode's band over the S camera tokens (blocks of C per timestamp), or none.
  std::vector<at::Tensor> forward(const at::Tensor& tokens, int64_t num_iterations = 4, const TimeBand& band = {});

  // The step path: one cache per (iteration, trunk block), each over the C camera tokens of a
  // timestamp, so that every iteration's trunk sees exactly what the banded batch trunk sees.
  struct StreamState {
    int64_t timestamps = 0;
    std::vector<KvRing> rings;  // [iteration · trunk_depth + block]
    int64_t bytes() const;
  };
  StreamState begin_stream(int64_t batch, int64_t cameras, const TimeBand& band, int64_t num_iterations,
                           const at::TensorOptions& options) const;
  // tokens [B, C, P', dim_in] of one timestamp -> one pose encoding [B, C, 9] per iteration.
  std::vector<at::Tensor> step(const at::Tensor& tokens, StreamState& state);

  const CameraHeadOptions& options() const { return options_; }

  // Registered in the official order, under the official names:
  torch::nn::ModuleList trunk{nullptr};                // trunk_depth × Block (no qk-norm, no RoPE)
  torch::nn::LayerNorm token_norm{nullptr};            // on the camera token, eps 1e-5
  torch::nn::LayerNorm trunk_norm{nullptr};            // after the trunk, eps 1e-5
  at::Tensor empty_pose_tokens;                        // [1, 1, 9], the input of iteration 0
  torch::nn::Linear embed_pose{nullptr};               // 9 -> dim_in
  torch::nn::Sequential poseLN_modulation{nullptr};    // SiLU, Linear dim_in -> 3·dim_in
  Mlp pose_branch{nullptr};                            // dim_in -> dim_in/2 (GELU) -> 9
  // adaln_norm (LayerNorm without affine, eps 1e-6) has no parameters and is applied functionally.

 private:
  // The refinement loop; trunk(x, iteration) runs the trunk blocks of one iteration.
  std::vector<at::Tensor> refine(const at::Tensor& tokens, int64_t num_iterations,
                                 const std::function<at::Tensor(at::Tensor, int64_t)>& trunk_pass);
  CameraHeadOptions options_;
  std::vector<Block> blocks_;  // typed handles to the modules in `trunk`
};
TORCH_MODULE(CameraHead);

}  // namespace trig::model
