#include "trig/model/dpt_head.h"
#include "trig/model/layers.h"
#include "trig/core/compat.h"
#include "trig/model/winograd.h"

#include <ATen/ATen.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/linear.h>
#include <torch/csrc/jit/frontend/tracer.h>

#include <cmath>

namespace trig::model {
namespace {

// [n] positions (any floating dtype) -> [n, 2K] float32 = [sin(p·ω), cos(p·ω)], ω_k = 100^(−k/K)
// (VGGT make_sincos_pos_embed with embed_dim = 2K). The product is taken in float64: VGGT's einsum
// promotes the float32 positions to the float64 frequencies.
at::Tensor sincos_table(const at::Tensor& pos, int64_t half_channels) {
  const int64_t k = half_channels / 2;
  auto omega = at::arange(k, pos.options().dtype(at::kDouble));
  omega = omega / (static_cast<double>(half_channels) / 2.0);
  omega = at::reciprocal(at::pow(100.0, omega));
  const auto angles = pos.to(at::kDouble).unsqueeze(1) * omega.unsqueeze(0);  // [n, K]
  return at::cat({at::sin(angles), at::cos(angles)}, 1).to(at::kFloat);
}

// The u and v tables of the embedding, already scaled by `ratio` (float32, as VGGT scales the
// float32 embedding): u [C/2, w], v [C/2, h].
std::pair<at::Tensor, at::Tensor> scaled_uv_tables(int64_t channels, int64_t h, int64_t w, int64_t image_width,
                                                   int64_t image_height, double ratio, at::TensorOptions grid) {
  TORCH_CHECK(channels % 4 == 0, "UV position embedding: channels must be a multiple of 4, got ", channels);
  TORCH_CHECK(image_width > 0 && image_height > 0, "UV position embedding: bad image size ", image_width, "x",
              image_height);
  const double aspect = static_cast<double>(image_width) / static_cast<double>(image_height);
  const auto [u, v] = uv_grid(h, w, aspect, grid);
  return {(sincos_table(u, channels / 2) * ratio).t(), (sincos_table(v, channels / 2) * ratio).t()};
}

// F.interpolate(bilinear, align_corners=True) to an explicit size; VGGT's custom_interpolate splits
// the batch only to stay below an INT_MAX limit, which does not change the numbers.
at::Tensor interpolate_bilinear(const at::Tensor& x, int64_t out_h, int64_t out_w) {
  constexpr int64_t kMaxElements = 1610612736;
  const int64_t elements = out_h * out_w * x.size(0) * x.size(1);
  if (elements > kMaxElements) {
    std::vector<at::Tensor> parts;
    for (const auto& chunk : x.chunk(elements / kMaxElements + 1, 0)) {
      parts.push_back(at::upsample_bilinear2d(chunk, {out_h, out_w}, /*align_corners=*/true, c10::nullopt, c10::nullopt));
    }
    return at::cat(parts, 0);
  }
  return at::upsample_bilinear2d(x, {out_h, out_w}, /*align_corners=*/true, c10::nullopt, c10::nullopt);
}

torch::nn::Conv2d conv(int64_t in, int64_t out, int64_t kernel, int64_t stride, int64_t padding, bool bias = true) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, kernel).stride(stride).padding(padding).bias(bias));
}

}  // namespace

at::Tensor apply_head_activation(const at::Tensor& x, HeadActivation activation) {
  switch (activation) {
    case HeadActivation::kExp:
      return at::exp(x);
    case HeadActivation::kInvLog:
      return at::sign(x) * at::expm1(at::abs(x));
    case HeadActivation::kExpPlusOne:
      return at::exp(x) + 1;  // not in place: exp's backward needs its result
    case HeadActivation::kLinear:
      return x;
  }
  TORCH_CHECK(false, "apply_head_activation: unknown activation");
}

std::pair<at::Tensor, at::Tensor> uv_grid(int64_t height, int64_t width, double aspect_ratio,
                                          at::TensorOptions options) {
  TORCH_CHECK(height > 0 && width > 0, "uv_grid: bad grid size ", height, "x", width);
  // Same expression order as VGGT's create_uv_grid (Python floats are doubles; ** is C pow).
  const double diag = std::pow(std::pow(aspect_ratio, 2.0) + 1.0, 0.5);
  const double span_x = aspect_ratio / diag;
  const double span_y = 1.0 / diag;
  const double w = static_cast<double>(width), h = static_cast<double>(height);
  const double left_x = -span_x * (w - 1) / w, right_x = span_x * (w - 1) / w;
  const double top_y = -span_y * (h - 1) / h, bottom_y = span_y * (h - 1) / h;
  return {at::linspace(left_x, right_x, width, options), at::linspace(top_y, bottom_y, height, options)};
}

at::Tensor uv_position_embedding(int64_t height, int64_t width, int64_t channels, double aspect_ratio,
                                 at::TensorOptions grid_options) {
  TORCH_CHECK(channels % 4 == 0, "uv_position_embedding: channels must be a multiple of 4, got ", channels);
  const auto [u, v] = uv_grid(height, width, aspect_ratio, grid_options);
  const int64_t half = channels / 2;
  const auto u_emb = sincos_table(u, half).unsqueeze(0).expand({height, width, half});
  const auto v_emb = sincos_table(v, half).unsqueeze(1).expand({height, width, half});
  return at::cat({u_emb, v_emb}, -1);
}

void add_uv_position_embedding_(at::Tensor& x, int64_t image_width, int64_t image_height, double ratio) {
  TORCH_CHECK(x.dim() == 4, "add_uv_position_embedding: expected [N, C, h, w], got ", x.sizes());
  const int64_t c = x.size(1), h = x.size(2), w = x.size(3), half = c / 2;
  auto [u, v] = scaled_uv_tables(c, h, w, image_width, image_height, ratio, x.options());
  const auto promoted = at::promote_types(x.scalar_type(), at::kFloat);
  if (promoted != x.scalar_type()) x = x.to(promoted);
  // Broadcast adds: u varies along w, v along h; no [C, h, w] table is materialised.
  x.narrow(1, 0, half).add_(u.view({1, half, 1, w}));
  x.narrow(1, half, half).add_(v.view({1, half, h, 1}));
}

at::Tensor add_uv_position_embedding(const at::Tensor& x, int64_t image_width, int64_t image_height, double ratio) {
  auto out = x.to(at::promote_types(x.scalar_type(), at::kFloat), /*non_blocking=*/false, /*copy=*/true);
  add_uv_position_embedding_(out, image_width, image_height, ratio);
  return out;
}

// Whether `conv` is the convolution winograd_conv3x3 computes: stride 1, zero padding 1, dilation 1,
// one group (the DPT heads' 3×3 convolutions; any other module takes its own forward).
bool is_plain_3x3(const torch::nn::Conv2d& conv) {
  const auto& o = conv->options;
  const auto* padding = compat::variant_get_if<torch::ExpandingArray<2>>(&o.padding());
  const auto ones = [](const torch::ExpandingArray<2>& a) { return (*a)[0] == 1 && (*a)[1] == 1; };
  return ones(o.stride()) && ones(o.dilation()) && padding != nullptr && ones(*padding) && o.groups() == 1 &&
         compat::variant_holds<torch::enumtype::kZeros>(o.padding_mode());
}

at::Tensor conv3x3(torch::nn::Conv2d conv, const at::Tensor& x, bool winograd) {
  const auto& w = conv->weight;
  if (winograd && !torch::jit::tracer::isTracing() && is_plain_3x3(conv) && winograd_conv3x3_applies(x, w) &&
      winograd_conv3x3_pays_off(w.size(1), w.size(0))) {
    return winograd_conv3x3(x, w, conv->options.bias() ? conv->bias : at::Tensor());
  }
  return conv->forward(x);
}

ResidualConvUnitImpl::ResidualConvUnitImpl(int64_t features, bool winograd) : winograd_(winograd) {
  conv1 = register_module("conv1", conv(features, features, 3, 1, 1));
  conv2 = register_module("conv2", conv(features, features, 3, 1, 1));
}

at::Tensor ResidualConvUnitImpl::forward(const at::Tensor& x) {
  // VGGT's nn.ReLU(inplace=True) overwrites x with relu(x) before the skip add, so the skip carries
  // relu(x), not x (vggt.md §7.4).
  const auto r = at::relu(x);
  auto y = conv3x3(conv1, r, winograd_);
  y.relu_();
  y = conv3x3(conv2, y, winograd_);
  return y.add_(r);
}

FeatureFusionBlockImpl::FeatureFusionBlockImpl(int64_t features, bool has_residual, bool winograd) {
  out_conv = register_module("out_conv", conv(features, features, 1, 1, 0));
  if (has_residual) resConfUnit1 = register_module("resConfUnit1", ResidualConvUnit(features, winograd));
  resConfUnit2 = register_module("resConfUnit2", ResidualConvUnit(features, winograd));
}

at::Tensor FeatureFusionBlockImpl::forward(const at::Tensor& x, const at::Tensor& skip, at::IntArrayRef size) {
  TORCH_CHECK(skip.defined() == has_residual(), "FeatureFusionBlock: a skip input is ",
              has_residual() ? "required" : "not accepted", " by this block");
  TORCH_CHECK(size.empty() || size.size() == 2, "FeatureFusionBlock: size must be {h, w} or empty");
  at::Tensor out = has_residual() ? resConfUnit1->forward(skip).add_(x) : x;  // x + RCU1(skip)
  out = resConfUnit2->forward(out);
  // No size: VGGT's scale_factor 2, turned into the size int(h·2) × int(w·2).
  const int64_t out_h = size.empty() ? out.size(2) * 2 : size[0];
  const int64_t out_w = size.empty() ? out.size(3) * 2 : size[1];
  out = interpolate_bilinear(out, out_h, out_w);
  return out_conv->forward(out);
}

DptScratchImpl::DptScratchImpl(const std::vector<int64_t>& in_channels, int64_t features, int64_t output_dim,
                               bool winograd)
    : winograd_(winograd) {
  TORCH_CHECK(in_channels.size() == 4, "DptScratch: expected 4 input channel counts, got ", in_channels.size());
  layer1_rn = register_module("layer1_rn", conv(in_channels[0], features, 3, 1, 1, /*bias=*/false));
  layer2_rn = register_module("layer2_rn", conv(in_channels[1], features, 3, 1, 1, /*bias=*/false));
  layer3_rn = register_module("layer3_rn", conv(in_channels[2], features, 3, 1, 1, /*bias=*/false));
  layer4_rn = register_module("layer4_rn", conv(in_channels[3], features, 3, 1, 1, /*bias=*/false));
  refinenet1 = register_module("refinenet1", FeatureFusionBlock(features, true, winograd));
  refinenet2 = register_module("refinenet2", FeatureFusionBlock(features, true, winograd));
  refinenet3 = register_module("refinenet3", FeatureFusionBlock(features, true, winograd));
  refinenet4 = register_module("refinenet4", FeatureFusionBlock(features, false, winograd));
  output_conv1 = register_module("output_conv1", conv(features, features / 2, 3, 1, 1));
  constexpr int64_t kHeadFeatures2 = 32;  // fixed in VGGT
  output_conv2_3x3_ = conv(features / 2, kHeadFeatures2, 3, 1, 1);
  output_conv2_1x1_ = conv(kHeadFeatures2, output_dim, 1, 1, 0);
  output_conv2 = register_module(
      "output_conv2", torch::nn::Sequential(output_conv2_3x3_, torch::nn::ReLU(torch::nn::ReLUOptions(/*inplace=*/true)),
                                            output_conv2_1x1_));
}

at::Tensor DptScratchImpl::output_head(const at::Tensor& x) {
  return output_conv2_1x1_->forward(conv3x3(output_conv2_3x3_, x, winograd_).relu_());
}

DptHeadImpl::DptHeadImpl(const DptHeadOptions& o) : options_(o) {
  TORCH_CHECK(o.out_channels.size() == 4, "DptHead: out_channels must have 4 entries, got ", o.out_channels.size());
  TORCH_CHECK(o.intermediate_layer_idx.size() == 4, "DptHead: intermediate_layer_idx must have 4 entries, got ",
              o.intermediate_layer_idx.size());
  TORCH_CHECK(o.output_dim >= 2, "DptHead: output_dim must be >= 2 (values + confidence), got ", o.output_dim);
  TORCH_CHECK(o.features % 2 == 0 && o.features > 0, "DptHead: features must be positive and even, got ", o.features);
  if (o.pos_embed) {
    for (auto oc : o.out_channels) TORCH_CHECK(oc % 4 == 0, "DptHead: out_channels must be multiples of 4, got ", oc);
    TORCH_CHECK((o.features / 2) % 4 == 0, "DptHead: features/2 must be a multiple of 4, got ", o.features / 2);
  }

  norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({o.dim_in}).eps(1e-5)));
  projects = register_module("projects", torch::nn::ModuleList());
  for (auto oc : o.out_channels) {
    project_convs_.push_back(conv(o.dim_in, oc, 1, 1, 0));
    projects->push_back(project_convs_.back());
  }
  const auto& oc = o.out_channels;
  resize0_ = torch::nn::ConvTranspose2d(torch::nn::ConvTranspose2dOptions(oc[0], oc[0], 4).stride(4).padding(0));
  resize1_ = torch::nn::ConvTranspose2d(torch::nn::ConvTranspose2dOptions(oc[1], oc[1], 2).stride(2).padding(0));
  resize3_ = conv(oc[3], oc[3], 3, 2, 1);
  resize_layers = register_module("resize_layers", torch::nn::ModuleList());
  resize_layers->push_back(resize0_);
  resize_layers->push_back(resize1_);
  resize_layers->push_back(torch::nn::Identity());  // keeps index 2 (no keys), as in VGGT
  resize_layers->push_back(resize3_);
  scratch = register_module("scratch", DptScratch(oc, o.features, o.output_dim, o.winograd));
}

std::pair<at::Tensor, at::Tensor> DptHeadImpl::forward(const std::vector<at::Tensor>& layer_tokens, int64_t height,
                                                       int64_t width, int64_t patch_start_idx) {
  at::Tensor first;
  for (auto idx : options_.intermediate_layer_idx) {
    TORCH_CHECK(idx >= 0 && idx < static_cast<int64_t>(layer_tokens.size()) && layer_tokens[idx].defined(),
                "DptHead: aggregator layer ", idx, " is needed but not given (", layer_tokens.size(), " layers)");
    const auto& t = layer_tokens[idx];
    TORCH_CHECK(t.dim() == 4 && t.size(3) == options_.dim_in, "DptHead: layer ", idx, " tokens must be [B, S, P', ",
                options_.dim_in, "], got ", t.sizes());
    if (!first.defined()) first = t;
    TORCH_CHECK(t.sizes() == first.sizes(), "DptHead: layer ", idx, " tokens ", t.sizes(), " differ in shape from ",
                first.sizes());
  }
  const int64_t ps = options_.patch_size;
  TORCH_CHECK(height >= ps && width >= ps, "DptHead: image ", height, "x", width, " is smaller than one patch");
  const int64_t hp = height / ps, wp = width / ps;
  TORCH_CHECK(patch_start_idx >= 0 && first.size(2) - patch_start_idx == hp * wp, "DptHead: ", first.size(2),
              " tokens per frame minus patch_start_idx ", patch_start_idx, " != ", hp, "x", wp,
              " patches of a ", height, "x", width, " image");

  const int64_t s = first.size(1);
  const int64_t chunk = options_.frames_chunk_size <= 0 ? s : std::min(options_.frames_chunk_size, s);
  const bool recompute = options_.checkpoint_activations && is_training() && at::GradMode::is_enabled() && first.requires_grad();
  auto run = [&](int64_t start, int64_t count) -> std::pair<at::Tensor, at::Tensor> {
    if (!recompute) return forward_frames(layer_tokens, height, width, patch_start_idx, start, count);
    // Only the tapped layers are inputs; the others stay undefined in the recomputation.
    const auto& idx = options_.intermediate_layer_idx;
    std::vector<at::Tensor> taps;
    for (auto i : idx) taps.push_back(layer_tokens[i]);
    const auto n_layers = layer_tokens.size();
    auto out = checkpoint([this, idx, n_layers, height, width, patch_start_idx, start, count](const std::vector<at::Tensor>& in) {
      std::vector<at::Tensor> layers(n_layers);
      for (size_t k = 0; k < idx.size(); ++k) layers[idx[k]] = in[k];
      auto [v, c] = forward_frames(layers, height, width, patch_start_idx, start, count);
      return std::vector<at::Tensor>{v, c};
    }, taps);
    return std::make_pair(out[0], out[1]);
  };
  if (chunk >= s) return run(0, s);
  std::vector<at::Tensor> values, confidence;
  for (int64_t start = 0; start < s; start += chunk) {
    auto [v, c] = run(start, std::min(chunk, s - start));
    values.push_back(std::move(v));
    confidence.push_back(std::move(c));
  }
  return {at::cat(values, 1), at::cat(confidence, 1)};
}

std::pair<at::Tensor, at::Tensor> DptHeadImpl::forward_frames(const std::vector<at::Tensor>& layer_tokens,
                                                              int64_t height, int64_t width, int64_t patch_start_idx,
                                                              int64_t frame_start, int64_t frames) {
  const int64_t ps = options_.patch_size, hp = height / ps, wp = width / ps;
  const int64_t b = layer_tokens[options_.intermediate_layer_idx[0]].size(0);
  const int64_t n = b * frames, c = options_.dim_in;

  std::vector<at::Tensor> levels(4);
  for (size_t l = 0; l < 4; ++l) {
    const auto& t = layer_tokens[options_.intermediate_layer_idx[l]];
    auto x = t.narrow(1, frame_start, frames).narrow(2, patch_start_idx, hp * wp).reshape({n, hp * wp, c});
    x = norm->forward(x);
    // Tokens in raster order -> feature map; channels-last, that is a view of the tokens.
    x = options_.channels_last ? x.reshape({n, hp, wp, c}).permute({0, 3, 1, 2})
                               : x.permute({0, 2, 1}).reshape({n, c, hp, wp});
    x = project_convs_[l]->forward(x);
    if (options_.pos_embed) add_uv_position_embedding_(x, width, height);
    switch (l) {
      case 0: x = resize0_->forward(x); break;
      case 1: x = resize1_->forward(x); break;
      case 2: break;  // Identity
      default: x = resize3_->forward(x); break;
    }
    levels[l] = std::move(x);
  }

  // Fusion, coarse to fine (VGGT scratch_forward); each level is dropped once fused.
  auto& sc = *scratch;
  auto l1 = conv3x3(sc.layer1_rn, levels[0], sc.winograd());
  auto l2 = conv3x3(sc.layer2_rn, levels[1], sc.winograd());
  auto l3 = conv3x3(sc.layer3_rn, levels[2], sc.winograd());
  auto l4 = conv3x3(sc.layer4_rn, levels[3], sc.winograd());
  levels.clear();
  auto out = sc.refinenet4->forward(l4, {}, l3.sizes().slice(2));
  l4.reset();
  out = sc.refinenet3->forward(out, l3, l2.sizes().slice(2));
  l3.reset();
  out = sc.refinenet2->forward(out, l2, l1.sizes().slice(2));
  l2.reset();
  out = sc.refinenet1->forward(out, l1);
  l1.reset();
  out = conv3x3(sc.output_conv1, out, sc.winograd());

  out = interpolate_bilinear(out, hp * ps, wp * ps);
  if (options_.pos_embed) add_uv_position_embedding_(out, width, height);
  out = sc.output_head(out);  // [N, output_dim, H', W']

  // activate_head: the last channel is the confidence, the others the values; channels last.
  const int64_t od = options_.output_dim, oh = out.size(2), ow = out.size(3);
  auto values = apply_head_activation(out.narrow(1, 0, od - 1), options_.activation)
                    .permute({0, 2, 3, 1})
                    .reshape({b, frames, oh, ow, od - 1});
  auto conf = apply_head_activation(out.select(1, od - 1), options_.conf_activation).reshape({b, frames, oh, ow});
  return {values.contiguous(), conf.contiguous()};
}

}  // namespace trig::model
