#include "trig/data/transforms.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include "trig/core/error.h"
#include "trig/core/profiling.h"

namespace trig::data {

void ResizeOptions::check() const {
  TRIG_CHECK(patch_size > 0, "", "patch_size", "must be > 0");
  TRIG_CHECK(width > 0 && width % patch_size == 0, "", "width", "must be a positive multiple of ", patch_size, ", got ", width);
  TRIG_CHECK(height > 0 && height % patch_size == 0, "", "height", "must be a positive multiple of ", patch_size, ", got ",
             height);
}

int64_t resized_height(int64_t width, int64_t height, const ResizeOptions& o) {
  const double h = static_cast<double>(height) * static_cast<double>(o.width) / static_cast<double>(width);
  return static_cast<int64_t>(std::nearbyint(h / o.patch_size)) * o.patch_size;  // round half to even, like Python
}

Eigen::Matrix3d scale_intrinsics(const Eigen::Matrix3d& K, int64_t w0, int64_t h0, int64_t w1, int64_t h1) {
  const double sx = static_cast<double>(w1) / w0, sy = static_cast<double>(h1) / h0;
  Eigen::Matrix3d out = K;
  out(0, 0) *= sx;
  out(0, 1) *= sx;
  out(0, 2) = sx * (K(0, 2) + 0.5) - 0.5;
  out(1, 1) *= sy;
  out(1, 2) = sy * (K(1, 2) + 0.5) - 0.5;
  return out;
}

at::Tensor resize_depth_nearest_valid(const at::Tensor& depth, int64_t height, int64_t width) {
  TORCH_CHECK(depth.dim() == 2, "resize_depth_nearest_valid: expected [H,W], got ", depth.sizes());
  TORCH_CHECK(height > 0 && width > 0, "resize_depth_nearest_valid: empty target ", height, "x", width);
  StageTimer timer(Stage::kDepth);
  const int64_t h0 = depth.size(0), w0 = depth.size(1);
  const auto d = depth.to(at::kFloat).contiguous();
  if (h0 == height && w0 == width) return d.clone();
  const double sx = static_cast<double>(width) / w0, sy = static_cast<double>(height) / h0;
  // Source pixel -> the target pixel containing its centre, and target pixel -> its nearest source
  // pixel (for targets that receive nothing, i.e. when upsampling).
  std::vector<int64_t> tu(w0), tv(h0), su(width), sv(height);
  for (int64_t x = 0; x < w0; ++x) tu[x] = std::clamp<int64_t>(static_cast<int64_t>(std::floor((x + 0.5) * sx)), 0, width - 1);
  for (int64_t y = 0; y < h0; ++y) tv[y] = std::clamp<int64_t>(static_cast<int64_t>(std::floor((y + 0.5) * sy)), 0, height - 1);
  for (int64_t x = 0; x < width; ++x) su[x] = std::clamp<int64_t>(static_cast<int64_t>(std::floor((x + 0.5) / sx)), 0, w0 - 1);
  for (int64_t y = 0; y < height; ++y) sv[y] = std::clamp<int64_t>(static_cast<int64_t>(std::floor((y + 0.5) / sy)), 0, h0 - 1);
  auto out = at::full({height, width}, std::numeric_limits<float>::infinity(), at::kFloat);
  float* o = out.data_ptr<float>();
  const float* src = d.data_ptr<float>();
  constexpr float kMax = std::numeric_limits<float>::max();
  for (int64_t y = 0; y < h0; ++y) {
    const float* row = src + y * w0;
    float* orow = o + tv[y] * width;
    for (int64_t x = 0; x < w0; ++x) {
      const float v = row[x];
      // Positive and finite (NaN fails both comparisons).
      if (v > 0.f && v <= kMax) {
        float& cell = orow[tu[x]];
        cell = std::min(cell, v);
      }
    }
  }
  for (int64_t y = 0; y < height; ++y) {
    for (int64_t x = 0; x < width; ++x) {
      float& v = o[y * width + x];
      if (std::isinf(v)) v = src[sv[y] * w0 + su[x]];
      if (!(v > 0.f && std::isfinite(v))) v = 0.f;
    }
  }
  return out;
}

std::pair<int64_t, int64_t> resized_size(int64_t width, int64_t height, const ResizeOptions& o) {
  const int64_t h1 = resized_height(width, height, o);
  TRIG_CHECK(h1 > 0, "", "resize", "image ", width, "x", height, " becomes empty at width ", o.width);
  return {o.width, h1};
}

View finish_model_input(at::Tensor image, at::Tensor depth, const Eigen::Matrix3d& K, int64_t w0, int64_t h0,
                        const ResizeOptions& o) {
  const auto [w1, h1] = resized_size(w0, h0, o);
  TORCH_CHECK(image.dim() == 3 && image.size(0) == 3 && image.size(1) == h1 && image.size(2) == w1,
              "finish_model_input: image must be [3,", h1, ",", w1, "], got ", image.sizes());
  TORCH_CHECK(!depth.defined() || (depth.dim() == 2 && depth.size(0) == h1 && depth.size(1) == w1),
              "finish_model_input: depth must be [", h1, ",", w1, "], got ", depth.sizes());
  Eigen::Matrix3d k = scale_intrinsics(K, w0, h0, w1, h1);
  at::Tensor img = std::move(image), d = std::move(depth);
  // Centre crop or pad the rows to the configured height (top = difference // 2).
  if (h1 > o.height) {
    const int64_t top = (h1 - o.height) / 2;
    img = img.narrow(1, top, o.height);
    if (d.defined()) d = d.narrow(0, top, o.height);
    k(1, 2) -= top;
  } else if (h1 < o.height) {
    const int64_t top = (o.height - h1) / 2;
    auto padded = at::full({3, o.height, w1}, o.pad_value, img.options());
    padded.narrow(1, top, h1).copy_(img);
    img = padded;
    if (d.defined()) {
      auto pd = at::zeros({o.height, w1}, d.options());
      pd.narrow(0, top, h1).copy_(d);
      d = pd;
    }
    k(1, 2) += top;
  }
  View out;
  out.image = img.contiguous();
  out.depth = d.defined() ? d.contiguous() : d;
  out.K = k;
  return out;
}

View to_model_input(const at::Tensor& image, const at::Tensor& depth, const Eigen::Matrix3d& K, const ResizeOptions& o) {
  TORCH_CHECK(image.dim() == 3 && image.size(0) == 3, "to_model_input: image must be [3,H,W], got ", image.sizes());
  const int64_t h0 = image.size(1), w0 = image.size(2);
  const auto [w1, h1] = resized_size(w0, h0, o);
  at::Tensor img = image.to(at::kFloat).unsqueeze(0);
  if (h1 != h0 || w1 != w0) {
    StageTimer timer(Stage::kResize);
    img = at::_upsample_bicubic2d_aa(img, {h1, w1}, /*align_corners=*/false, c10::nullopt, c10::nullopt);
  }
  img = img.squeeze(0).clamp(0.0, 1.0);
  at::Tensor d;
  if (depth.defined()) {
    TORCH_CHECK(depth.dim() == 2 && depth.size(0) == h0 && depth.size(1) == w0, "to_model_input: depth ", depth.sizes(),
                " does not match the image ", image.sizes());
    d = resize_depth_nearest_valid(depth, h1, w1);
  }
  return finish_model_input(img, d, K, w0, h0, o);
}

at::Tensor color_jitter(const at::Tensor& images, const ColorJitterOptions& o, at::Generator generator) {
  if (o.probability <= 0) return images;
  auto u = at::rand({4}, generator, at::kDouble);
  if (u[0].item<double>() >= o.probability) return images;
  const double b = 1 + o.brightness * (2 * u[1].item<double>() - 1);
  const double c = 1 + o.contrast * (2 * u[2].item<double>() - 1);
  const double s = 1 + o.saturation * (2 * u[3].item<double>() - 1);
  // ITU-R 601 luma, as torchvision.
  const auto weights = at::tensor({0.299, 0.587, 0.114}, images.options()).view({3, 1, 1});
  auto x = images * b;
  const auto grey = (x * weights).sum(-3, /*keepdim=*/true);
  x = (x - grey.mean({-2, -1}, true)) * c + grey.mean({-2, -1}, true);
  const auto grey2 = (x * weights).sum(-3, true);
  x = (x - grey2) * s + grey2;
  return x.clamp(0.0, 1.0);
}

}  // namespace trig::data
