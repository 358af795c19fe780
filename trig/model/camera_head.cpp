#include "trig/model/camera_head.h"

#include <ATen/ATen.h>
#include <torch/nn/modules/activation.h>

namespace trig::model {

at::Tensor activate_pose_encoding(const at::Tensor& pose_enc) {
  TORCH_CHECK(pose_enc.size(-1) == kPoseEncodingDim, "activate_pose_encoding: expected [..., 9], got ",
              pose_enc.sizes());
  return at::cat({pose_enc.narrow(-1, 0, 7), at::relu(pose_enc.narrow(-1, 7, 2))}, -1);
}

CameraHeadImpl::CameraHeadImpl(const CameraHeadOptions& o) : options_(o) {
  TORCH_CHECK(o.dim_in > 0 && o.dim_in % 2 == 0, "CameraHead: dim_in must be positive and even, got ", o.dim_in);
  TORCH_CHECK(o.trunk_depth >= 1, "CameraHead: trunk_depth must be >= 1, got ", o.trunk_depth);
  const int64_t d = o.dim_in;

  // Registration order follows the official module, so named_parameters() lists the keys in the
  // order of VGGT's state dict (own parameter empty_pose_tokens first, then the children).
  empty_pose_tokens = register_parameter("empty_pose_tokens", at::zeros({1, 1, kPoseEncodingDim}));
  trunk = register_module("trunk", torch::nn::ModuleList());
  BlockOptions block;
  block.dim = d;
  block.num_heads = o.num_heads;
  block.mlp_ratio = o.mlp_ratio;
  block.init_values = o.init_values;
  block.norm_eps = 1e-5;
  block.qk_norm = false;
  block.rope_frequency = 0.0;
  for (int64_t i = 0; i < o.trunk_depth; ++i) {
    blocks_.push_back(Block(block));
    trunk->push_back(blocks_.back());
  }
  token_norm = register_module("token_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d}).eps(1e-5)));
  trunk_norm = register_module("trunk_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({d}).eps(1e-5)));
  embed_pose = register_module("embed_pose", torch::nn::Linear(kPoseEncodingDim, d));
  poseLN_modulation = register_module(
      "poseLN_modulation", torch::nn::Sequential(torch::nn::SiLU(), torch::nn::Linear(d, 3 * d)));
  pose_branch = register_module("pose_branch", Mlp(d, d / 2, kPoseEncodingDim));
}

std::vector<at::Tensor> CameraHeadImpl::forward(const at::Tensor& tokens, int64_t num_iterations, const TimeBand& band) {
  return refine(tokens, num_iterations, [&](at::Tensor x, int64_t) {
    for (auto& blk : blocks_) x = blk->forward(x, {}, band);
    return x;
  });
}

int64_t CameraHeadImpl::StreamState::bytes() const {
  int64_t total = 0;
  for (const auto& r : rings) total += r.bytes();
  return total;
}

CameraHeadImpl::StreamState CameraHeadImpl::begin_stream(int64_t batch, int64_t cameras, const TimeBand& band,
                                                         int64_t num_iterations, const at::TensorOptions& options) const {
  TORCH_CHECK(band.enabled() && band.block == cameras, "CameraHead: the step path needs the causal band over ", cameras,
              " cameras");
  StreamState st;
  const int64_t heads = options_.num_heads, hd = options_.dim_in / options_.num_heads;
  for (int64_t i = 0; i < num_iterations * options_.trunk_depth; ++i) st.rings.emplace_back(batch, heads, cameras, hd, band, options);
  return st;
}

std::vector<at::Tensor> CameraHeadImpl::step(const at::Tensor& tokens, StreamState& state) {
  const int64_t depth = options_.trunk_depth;
  const int64_t iterations = static_cast<int64_t>(state.rings.size()) / depth;
  TORCH_CHECK(iterations >= 1, "CameraHead::step: the stream state has no caches (begin_stream first)");
  const int64_t t = state.timestamps;
  auto out = refine(tokens, iterations, [&](at::Tensor x, int64_t it) {
    for (int64_t k = 0; k < depth; ++k) x = blocks_[static_cast<size_t>(k)]->step(x, {}, state.rings[static_cast<size_t>(it * depth + k)], t);
    return x;
  });
  ++state.timestamps;
  return out;
}

std::vector<at::Tensor> CameraHeadImpl::refine(const at::Tensor& tokens, int64_t num_iterations,
                                               const std::function<at::Tensor(at::Tensor, int64_t)>& trunk_pass) {
  TORCH_CHECK(tokens.dim() == 4 && tokens.size(3) == options_.dim_in && tokens.size(2) >= 1,
              "CameraHead: expected tokens [B, S, P', ", options_.dim_in, "], got ", tokens.sizes());
  TORCH_CHECK(num_iterations >= 1, "CameraHead: num_iterations must be >= 1, got ", num_iterations);
  const int64_t b = tokens.size(0), s = tokens.size(1), d = options_.dim_in;

  const auto c = token_norm->forward(tokens.select(2, 0));  // [B, S, C], fixed over the iterations
  // adaln_norm(c) does not change between iterations either; VGGT recomputes it, same values.
  const auto c_normed = at::layer_norm(c, {d}, /*weight=*/{}, /*bias=*/{}, /*eps=*/1e-6);

  std::vector<at::Tensor> outputs;
  outputs.reserve(static_cast<size_t>(num_iterations));
  at::Tensor pose;  // the raw (pre-activation) running sum; the activation is only for the outputs
  for (int64_t it = 0; it < num_iterations; ++it) {
    const auto embedded = it == 0 ? embed_pose->forward(empty_pose_tokens.expand({b, s, kPoseEncodingDim}))
                                  : embed_pose->forward(pose.detach());
    const auto mod = poseLN_modulation->forward(embedded).chunk(3, -1);  // shift, scale, gate
    // DiT-style adaLN: gate · (LN(c)·(1 + scale) + shift), plus the unmodulated token.
    auto x = mod[2] * (c_normed * (1 + mod[1]) + mod[0]) + c;
    x = trunk_pass(x, it);
    const auto delta = pose_branch->forward(trunk_norm->forward(x));
    // VGGT detaches the running sum too ("to avoid backprop through time"): a later iteration's loss
    // reaches only its own delta, not the earlier iterations' trunk passes. Values are unchanged.
    pose = it == 0 ? delta : pose.detach() + delta;
    outputs.push_back(activate_pose_encoding(pose));
  }
  return outputs;
}

}  // namespace trig::model
