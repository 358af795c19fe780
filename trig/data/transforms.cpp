#include "trig/data/transforms.h"

#include <cmath>
#include <limits>

#include "trig/core/error.h"
#include "trig/data/lidar.h"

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
  const int64_t h0 = depth.size(0), w0 = depth.size(1);
  const auto d = depth.to(at::kFloat).contiguous();
  if (h0 == height && w0 == width) return d.clone();
  const double sx = static_cast<double>(width) / w0, sy = static_cast<double>(height) / h0;
  // Scatter every valid source pixel to the target pixel containing its centre, keeping the minimum.
  const auto opts = at::TensorOptions().dtype(at::kLong);
  const auto tu = ((at::arange(w0, opts.dtype(at::kDouble)) + 0.5) * sx).floor().clamp(0, width - 1).to(at::kLong);
  const auto tv = ((at::arange(h0, opts.dtype(at::kDouble)) + 0.5) * sy).floor().clamp(0, height - 1).to(at::kLong);
  const auto target = (tv.view({h0, 1}) * width + tu.view({1, w0})).reshape({-1});
  const auto flat = d.reshape({-1});
  const auto valid = (flat > 0) & flat.isfinite();
  auto out = scatter_min(height * width, target.masked_select(valid), flat.masked_select(valid));
  // Targets that received nothing sample their nearest source pixel (upsampling; 0 stays 0).
  const auto su = ((at::arange(width, opts.dtype(at::kDouble)) + 0.5) / sx).floor().clamp(0, w0 - 1).to(at::kLong);
  const auto sv = ((at::arange(height, opts.dtype(at::kDouble)) + 0.5) / sy).floor().clamp(0, h0 - 1).to(at::kLong);
  const auto nearest = d.index_select(0, sv).index_select(1, su).reshape({-1});
  const auto empty = out.isinf();
  out = at::where(empty, nearest, out);
  out = at::where(out.isfinite() & (out > 0), out, at::zeros_like(out));
  return out.view({height, width});
}

View to_model_input(const at::Tensor& image, const at::Tensor& depth, const Eigen::Matrix3d& K, const ResizeOptions& o) {
  TORCH_CHECK(image.dim() == 3 && image.size(0) == 3, "to_model_input: image must be [3,H,W], got ", image.sizes());
  const int64_t h0 = image.size(1), w0 = image.size(2);
  const int64_t w1 = o.width, h1 = resized_height(w0, h0, o);
  TRIG_CHECK(h1 > 0, "", "resize", "image ", w0, "x", h0, " becomes empty at width ", o.width);
  View out;
  at::Tensor img = image.to(at::kFloat).unsqueeze(0);
  if (h1 != h0 || w1 != w0) {
    img = at::_upsample_bicubic2d_aa(img, {h1, w1}, /*align_corners=*/false, c10::nullopt, c10::nullopt);
  }
  img = img.squeeze(0).clamp(0.0, 1.0);
  Eigen::Matrix3d k = scale_intrinsics(K, w0, h0, w1, h1);
  at::Tensor d;
  if (depth.defined()) {
    TORCH_CHECK(depth.dim() == 2 && depth.size(0) == h0 && depth.size(1) == w0, "to_model_input: depth ", depth.sizes(),
                " does not match the image ", image.sizes());
    d = resize_depth_nearest_valid(depth, h1, w1);
  }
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
  out.image = img.contiguous();
  out.depth = d.defined() ? d.contiguous() : d;
  out.K = k;
  return out;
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
