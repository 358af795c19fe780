#include "trig/data/lidar.h"

#include <limits>

#include "trig/geometry/transform.h"

namespace trig::data {

at::Tensor transform_points(const Eigen::Matrix4d& cam_from_b, const at::Tensor& points_in_b) {
  TORCH_CHECK(points_in_b.dim() == 2 && points_in_b.size(1) >= 3, "transform_points: expected [N,3], got ", points_in_b.sizes());
  return geometry::transform_points(geometry::to_tensor(cam_from_b), points_in_b.narrow(1, 0, 3).to(at::kDouble));
}

at::Tensor scatter_min(int64_t size, const at::Tensor& index, const at::Tensor& values) {
  auto out = at::full({size}, std::numeric_limits<float>::infinity(), at::kFloat);
  if (index.numel() == 0) return out;
  const auto v = values.to(at::kFloat).reshape({-1});
  const auto i = index.to(at::kLong).reshape({-1});
  // Sort by value, then stably by index: the first entry of each index run is its minimum.
  const auto by_value = std::get<1>(at::sort(v, /*stable=*/true, 0, false));
  const auto i1 = i.index_select(0, by_value);
  const auto by_index = std::get<1>(at::sort(i1, /*stable=*/true, 0, false));
  const auto order = by_value.index_select(0, by_index);
  const auto is = i.index_select(0, order), vs = v.index_select(0, order);
  auto first = at::ones_like(is, at::kBool);
  if (is.size(0) > 1) first.narrow(0, 1, is.size(0) - 1).copy_(is.narrow(0, 1, is.size(0) - 1) != is.narrow(0, 0, is.size(0) - 1));
  out.index_put_({is.masked_select(first)}, vs.masked_select(first));
  return out;
}

at::Tensor depth_from_points(const at::Tensor& points_in_cam, const Eigen::Matrix3d& K, int64_t width, int64_t height,
                             double z_min, double z_max) {
  TORCH_CHECK(points_in_cam.dim() == 2 && points_in_cam.size(1) >= 3, "depth_from_points: expected [N,3], got ",
              points_in_cam.sizes());
  const auto p = points_in_cam.narrow(1, 0, 3).to(at::kDouble);
  const auto x = p.select(1, 0), y = p.select(1, 1), z = p.select(1, 2);
  const auto u = (K(0, 0) * x + K(0, 1) * y) / z + K(0, 2);
  const auto v = K(1, 1) * y / z + K(1, 2);
  const auto ui = u.round(), vi = v.round();
  const auto keep = (z > z_min) & (z < z_max) & (ui >= 0) & (ui < width) & (vi >= 0) & (vi < height) & z.isfinite();
  const auto index = (vi * width + ui).masked_select(keep).to(at::kLong);
  const auto out = scatter_min(height * width, index, z.masked_select(keep));
  return at::where(out.isinf(), at::zeros_like(out), out).view({height, width});
}

}  // namespace trig::data
