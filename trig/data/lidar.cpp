#include "trig/data/lidar.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "trig/data/transforms.h"
#include "trig/core/profiling.h"
#include "trig/geometry/transform.h"

namespace trig::data {
namespace {

// The z-buffer of depth_from_points: points (rows of `p`, float or double, row stride `stride`)
// through cam_from_b and K; a point lands in native pixel (round(u), round(v)) (half to even, as
// at::round), which maps to the target pixel holding its centre.
template <class T>
void bin_points(const T* p, int64_t n, int64_t stride, const Eigen::Matrix4d& cam_from_b, const Eigen::Matrix3d& K,
                int64_t width, int64_t height, int64_t out_width, int64_t out_height, double z_min, double z_max,
                float* zbuf) {
  const double sx = static_cast<double>(out_width) / static_cast<double>(width);
  const double sy = static_cast<double>(out_height) / static_cast<double>(height);
  const bool same = out_width == width && out_height == height;
  const Eigen::Matrix4d& T4 = cam_from_b;
  for (int64_t i = 0; i < n; ++i, p += stride) {
    const double x0 = static_cast<double>(p[0]), y0 = static_cast<double>(p[1]), z0 = static_cast<double>(p[2]);
    const double z = T4(2, 0) * x0 + T4(2, 1) * y0 + T4(2, 2) * z0 + T4(2, 3);
    if (!(z > z_min && z < z_max)) continue;  // also drops NaN
    const double x = T4(0, 0) * x0 + T4(0, 1) * y0 + T4(0, 2) * z0 + T4(0, 3);
    const double y = T4(1, 0) * x0 + T4(1, 1) * y0 + T4(1, 2) * z0 + T4(1, 3);
    const double ui = std::nearbyint((K(0, 0) * x + K(0, 1) * y) / z + K(0, 2));
    const double vi = std::nearbyint(K(1, 1) * y / z + K(1, 2));
    if (!(ui >= 0 && ui < static_cast<double>(width) && vi >= 0 && vi < static_cast<double>(height))) continue;
    int64_t tu = static_cast<int64_t>(ui), tv = static_cast<int64_t>(vi);
    if (!same) {
      tu = std::clamp<int64_t>(static_cast<int64_t>(std::floor((ui + 0.5) * sx)), 0, out_width - 1);
      tv = std::clamp<int64_t>(static_cast<int64_t>(std::floor((vi + 0.5) * sy)), 0, out_height - 1);
    }
    float& cell = zbuf[tv * out_width + tu];
    cell = std::min(cell, static_cast<float>(z));
  }
}

at::Tensor project(const at::Tensor& points, const Eigen::Matrix4d& cam_from_b, const Eigen::Matrix3d& K, int64_t width,
                   int64_t height, int64_t out_width, int64_t out_height, double z_min, double z_max) {
  TORCH_CHECK(points.dim() == 2 && points.size(1) >= 3, "depth_from_points: expected [N,3], got ", points.sizes());
  StageTimer timer(Stage::kDepth);
  TORCH_CHECK(width > 0 && height > 0 && out_width > 0 && out_height > 0, "depth_from_points: empty image ", width, "x",
              height, " -> ", out_width, "x", out_height);
  at::Tensor p = points;
  if (p.scalar_type() != at::kFloat && p.scalar_type() != at::kDouble) p = p.to(at::kDouble);
  if (p.stride(1) != 1) p = p.contiguous();
  auto out = at::full({out_height, out_width}, std::numeric_limits<float>::infinity(), at::kFloat);
  float* zbuf = out.data_ptr<float>();
  if (p.scalar_type() == at::kFloat) {
    bin_points(p.data_ptr<float>(), p.size(0), p.stride(0), cam_from_b, K, width, height, out_width, out_height, z_min, z_max, zbuf);
  } else {
    bin_points(p.data_ptr<double>(), p.size(0), p.stride(0), cam_from_b, K, width, height, out_width, out_height, z_min, z_max,
               zbuf);
  }
  const int64_t n = out_height * out_width;
  for (int64_t i = 0; i < n; ++i)
    if (std::isinf(zbuf[i])) zbuf[i] = 0.f;
  return out;
}

}  // namespace

at::Tensor transform_points(const Eigen::Matrix4d& cam_from_b, const at::Tensor& points_in_b) {
  TORCH_CHECK(points_in_b.dim() == 2 && points_in_b.size(1) >= 3, "transform_points: expected [N,3], got ", points_in_b.sizes());
  return geometry::transform_points(geometry::to_tensor(cam_from_b), points_in_b.narrow(1, 0, 3).to(at::kDouble));
}

at::Tensor scatter_min(int64_t size, const at::Tensor& index, const at::Tensor& values) {
  auto out = at::full({size}, std::numeric_limits<float>::infinity(), at::kFloat);
  if (index.numel() == 0) return out;
  const auto v = values.to(at::kFloat).contiguous().reshape({-1});
  const auto i = index.to(at::kLong).contiguous().reshape({-1});
  TORCH_CHECK(v.numel() == i.numel(), "scatter_min: ", i.numel(), " indices for ", v.numel(), " values");
  // min is order-independent: one pass, deterministic.
  float* o = out.data_ptr<float>();
  const float* vp = v.data_ptr<float>();
  const int64_t* ip = i.data_ptr<int64_t>();
  for (int64_t k = 0; k < i.numel(); ++k) {
    TORCH_CHECK(ip[k] >= 0 && ip[k] < size, "scatter_min: index ", ip[k], " out of range [0, ", size, ")");
    if (vp[k] < o[ip[k]]) o[ip[k]] = vp[k];
  }
  return out;
}

at::Tensor depth_from_points(const at::Tensor& points_in_cam, const Eigen::Matrix3d& K, int64_t width, int64_t height,
                             double z_min, double z_max) {
  return project(points_in_cam, Eigen::Matrix4d::Identity(), K, width, height, width, height, z_min, z_max);
}

at::Tensor depth_from_points(const at::Tensor& points_in_b, const Eigen::Matrix4d& cam_from_b, const Eigen::Matrix3d& K,
                             int64_t width, int64_t height, int64_t out_width, int64_t out_height, double z_min,
                             double z_max) {
  if (out_width > width || out_height > height) {
    return resize_depth_nearest_valid(project(points_in_b, cam_from_b, K, width, height, width, height, z_min, z_max),
                                      out_height, out_width);
  }
  return project(points_in_b, cam_from_b, K, width, height, out_width, out_height, z_min, z_max);
}

}  // namespace trig::data
