#pragma once
// VGGT's DPT head (vggt.md §7): dense prediction (depth or point map, plus confidence) from the patch
// tokens of four aggregator layers. State-dict keys equal the official `depth_head.*` / `point_head.*`.
//
// Shapes: layer tokens [B, S, P', dim_in] with P' = patch_start_idx + hp·wp (raster order);
// per level l the feature map goes [N, dim_in, hp, wp] -> projects -> [N, out_channels[l], hp, wp]
// -> resize -> ×4, ×2, ×1, ÷2 (k3 s2 p1: ceil) -> layer{l}_rn -> [N, features, ·, ·]; the fused map
// is [N, features/2, 8·hp, 8·wp] before the final bilinear resize to [N, features/2, hp·14, wp·14];
// N = B · (frames in the chunk). Outputs: values [B, S, H, W, output_dim-1], confidence [B, S, H, W].

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <utility>
#include <vector>

namespace trig::model {

enum class HeadActivation {
  kExp,         // exp(x)                 (VGGT "exp"; "expp0" for confidence)
  kInvLog,      // sign(x)·expm1(|x|)     (VGGT "inv_log")
  kExpPlusOne,  // 1 + exp(x)             (VGGT "expp1")
  kLinear,      // x
};
at::Tensor apply_head_activation(const at::Tensor& x, HeadActivation activation);

// VGGT's normalised UV grid (create_uv_grid): u_j = linspace(−sx·(w−1)/w, +sx·(w−1)/w, w),
// v_i likewise with sy, where sx = a/√(a²+1), sy = 1/√(a²+1), a = aspect_ratio (image W/H).
// Built in `dtype` (VGGT: the feature map's dtype) -> u [w], v [h].
std::pair<at::Tensor, at::Tensor> uv_grid(int64_t height, int64_t width, double aspect_ratio,
                                          at::TensorOptions options);

// VGGT's sinusoidal UV embedding (position_grid_to_embed, ω_k = 100^(−k/K), K = channels/4),
// without the 0.1 ratio: [h, w, channels] float32, channels [0, C/2) encode u as
// [sin(u·ω_0..K−1), cos(u·ω_0..K−1)], channels [C/2, C) encode v the same way. The products and
// sin/cos are computed in float64 and then cast to float32, as VGGT does.
at::Tensor uv_position_embedding(int64_t height, int64_t width, int64_t channels, double aspect_ratio,
                                 at::TensorOptions grid_options = at::TensorOptions().dtype(at::kFloat));

// x + ratio·embedding (VGGT _apply_pos_embed) for x [N, C, h, w], C % 4 == 0; the grid is built in
// x's dtype with aspect = image_width / image_height. The result dtype follows type promotion with
// the float32 embedding, as in VGGT.
at::Tensor add_uv_position_embedding(const at::Tensor& x, int64_t image_width, int64_t image_height,
                                     double ratio = 0.1);
// The same, in place on x (x is replaced by a promoted copy when promotion changes its dtype); the
// head uses it on fresh conv outputs to avoid one feature-map-sized copy.
void add_uv_position_embedding_(at::Tensor& x, int64_t image_width, int64_t image_height, double ratio = 0.1);

// A 3×3, stride-1, padding-1 convolution module applied to x: by Winograd F(4×4, 3×3)
// (trig/model/winograd.h) when `winograd` is set, x and the weight are CPU float32, the channel
// counts are those where it pays off (winograd_conv3x3_pays_off: from 64 in and 32 out) and no
// TorchScript trace is being recorded; otherwise by the module itself.
at::Tensor conv3x3(torch::nn::Conv2d conv, const at::Tensor& x, bool winograd);
// Whether conv has stride 1, zero padding 1, dilation 1 and one group (checked before the Winograd path).
bool is_plain_3x3(const torch::nn::Conv2d& conv);

// Residual conv unit, with the effect of VGGT's in-place ReLU (vggt.md §7.4):
// relu(x) + conv2(relu(conv1(relu(x)))). The input is not modified. x [N, F, h, w].
class ResidualConvUnitImpl : public torch::nn::Module {
 public:
  explicit ResidualConvUnitImpl(int64_t features, bool winograd = false);
  at::Tensor forward(const at::Tensor& x);
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr};  // 3×3, padding 1, bias

 private:
  bool winograd_ = false;
};
TORCH_MODULE(ResidualConvUnit);

// DPT feature fusion block: out_conv(resize(RCU2(x + RCU1(skip)))), bilinear with align_corners=True
// to `size`, or to floor(2h) × floor(2w) when `size` is empty. x, skip [N, F, h, w].
class FeatureFusionBlockImpl : public torch::nn::Module {
 public:
  FeatureFusionBlockImpl(int64_t features, bool has_residual, bool winograd = false);
  at::Tensor forward(const at::Tensor& x, const at::Tensor& skip = {}, at::IntArrayRef size = {});
  bool has_residual() const { return !resConfUnit1.is_empty(); }

  torch::nn::Conv2d out_conv{nullptr};               // 1×1
  ResidualConvUnit resConfUnit1{nullptr};             // on the skip input; absent in refinenet4
  ResidualConvUnit resConfUnit2{nullptr};             // after the merge
};
TORCH_MODULE(FeatureFusionBlock);

// The official `scratch` container (keys scratch.*).
class DptScratchImpl : public torch::nn::Module {
 public:
  DptScratchImpl(const std::vector<int64_t>& in_channels, int64_t features, int64_t output_dim, bool winograd = false);
  // output_conv2 applied to x: [N, features/2, H, W] -> [N, output_dim, H, W].
  at::Tensor output_head(const at::Tensor& x);
  bool winograd() const { return winograd_; }

  torch::nn::Conv2d layer1_rn{nullptr}, layer2_rn{nullptr}, layer3_rn{nullptr}, layer4_rn{nullptr};  // 3×3, no bias
  FeatureFusionBlock refinenet1{nullptr}, refinenet2{nullptr}, refinenet3{nullptr}, refinenet4{nullptr};
  torch::nn::Conv2d output_conv1{nullptr};     // 3×3, features -> features/2
  torch::nn::Sequential output_conv2{nullptr};  // conv 3×3 -> 32, ReLU, conv 1×1 -> output_dim

 private:
  bool winograd_ = false;
  torch::nn::Conv2d output_conv2_3x3_{nullptr}, output_conv2_1x1_{nullptr};  // typed handles into output_conv2
};
TORCH_MODULE(DptScratch);

struct DptHeadOptions {
  int64_t dim_in = 2048;
  int64_t patch_size = 14;
  int64_t output_dim = 2;  // values (output_dim − 1 channels) + 1 confidence channel
  HeadActivation activation = HeadActivation::kExp;
  HeadActivation conf_activation = HeadActivation::kExpPlusOne;
  int64_t features = 256;
  std::vector<int64_t> out_channels{256, 512, 1024, 1024};
  std::vector<int64_t> intermediate_layer_idx{4, 11, 17, 23};
  bool pos_embed = true;
  int64_t frames_chunk_size = 8;  // frames per chunk (memory only; the numbers do not change); <= 0: all
  bool checkpoint_activations = false;  // training: recompute each frame chunk in the backward pass
  // Feature maps in NHWC memory (channels-last strides of the same NCHW tensors): oneDNN convolves
  // them without reordering, the tokens become the first map without a copy, and the outputs are
  // already channels-last. The numbers equal the contiguous path's up to float rounding.
  bool channels_last = true;
  // The 3×3 stride-1 convolutions by Winograd F(4×4, 3×3) where that is faster (conv3x3 above): the
  // numbers equal the direct path's up to float rounding (relative RMS ~2e-6 per convolution).
  bool winograd = true;
};

class DptHeadImpl : public torch::nn::Module {
 public:
  explicit DptHeadImpl(const DptHeadOptions& options);

  // layer_tokens: indexed by aggregator layer; only the entries in intermediate_layer_idx must be
  // defined, each [B, S, P', dim_in]. height, width: the input image size (multiples of patch_size).
  // Returns {values [B, S, H, W, output_dim-1], confidence [B, S, H, W]}.
  std::pair<at::Tensor, at::Tensor> forward(const std::vector<at::Tensor>& layer_tokens, int64_t height,
                                            int64_t width, int64_t patch_start_idx);

  const DptHeadOptions& options() const { return options_; }
  void set_frames_chunk_size(int64_t frames) { options_.frames_chunk_size = frames; }

  torch::nn::LayerNorm norm{nullptr};         // shared by the four levels, eps 1e-5
  torch::nn::ModuleList projects{nullptr};    // 4 × 1×1 conv dim_in -> out_channels[l]
  torch::nn::ModuleList resize_layers{nullptr};  // ConvT k4s4, ConvT k2s2, Identity, Conv k3s2p1
  DptScratch scratch{nullptr};

 private:
  // Frames [frame_start, frame_start + frames) of every scene -> {values, confidence} for them.
  std::pair<at::Tensor, at::Tensor> forward_frames(const std::vector<at::Tensor>& layer_tokens, int64_t height,
                                                   int64_t width, int64_t patch_start_idx, int64_t frame_start,
                                                   int64_t frames);

  DptHeadOptions options_;
  std::vector<torch::nn::Conv2d> project_convs_;  // typed handles into `projects`
  torch::nn::ConvTranspose2d resize0_{nullptr}, resize1_{nullptr};
  torch::nn::Conv2d resize3_{nullptr};
};
TORCH_MODULE(DptHead);

}  // namespace trig::model
