#include "trig/io/colormap.h"

#include <opencv2/imgproc.hpp>

#include "trig/core/stats.h"

namespace trig::io {

at::Tensor colorize_depth(const at::Tensor& depth) {
  TORCH_CHECK(depth.dim() == 2, "colorize_depth: expected [H,W], got ", depth.sizes());
  const auto d = depth.to(at::kCPU, at::kFloat).contiguous();
  const int64_t h = d.size(0), w = d.size(1);
  const auto valid = (d > 0) & d.isfinite();
  auto inv = at::where(valid, 1.0 / d.clamp_min(1e-6), at::zeros_like(d));
  float lo = 0, hi = 1;
  if (valid.any().item<bool>()) {
    const auto v = inv.masked_select(valid);
    lo = static_cast<float>(quantile_of(v, 0.02));
    hi = static_cast<float>(quantile_of(v, 0.98));
  }
  const auto scaled = ((inv - lo) / std::max(hi - lo, 1e-6f) * 255).clamp(0, 255).to(at::kByte).contiguous();
  cv::Mat grey(static_cast<int>(h), static_cast<int>(w), CV_8UC1, scaled.data_ptr<uint8_t>());
  cv::Mat bgr;
  cv::applyColorMap(grey, bgr, cv::COLORMAP_TURBO);
  auto rgb = at::empty({h, w, 3}, at::kByte);
  cv::Mat out(static_cast<int>(h), static_cast<int>(w), CV_8UC3, rgb.data_ptr<uint8_t>());
  cv::cvtColor(bgr, out, cv::COLOR_BGR2RGB);
  rgb.masked_fill_(valid.logical_not().unsqueeze(-1), 0);
  return rgb.permute({2, 0, 1}).contiguous();
}

}  // namespace trig::io
