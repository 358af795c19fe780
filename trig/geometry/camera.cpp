#include "trig/geometry/camera.h"

#include "trig/core/error.h"

#include "trig/geometry/transform.h"

namespace trig::geometry {

at::Tensor points_in_cam_from_depth(const at::Tensor& depth, const at::Tensor& intrinsics) {
  TORCH_CHECK(depth.dim() >= 2, "points_in_cam_from_depth: depth must be [...,H,W], got ", depth.sizes());
  TORCH_CHECK(intrinsics.size(-1) == 3 && intrinsics.size(-2) == 3,
              "points_in_cam_from_depth: intrinsics must be [...,3,3], got ", intrinsics.sizes());
  const int64_t h = depth.size(-2), w = depth.size(-1);
  const auto opts = depth.options();
  const auto u = at::arange(w, opts).view({1, w});
  const auto v = at::arange(h, opts).view({h, 1});
  const auto k = intrinsics.to(depth.scalar_type());
  // [...,1,1] so that they broadcast over H, W.
  const auto fx = k.select(-2, 0).select(-1, 0).unsqueeze(-1).unsqueeze(-1);
  const auto fy = k.select(-2, 1).select(-1, 1).unsqueeze(-1).unsqueeze(-1);
  const auto cx = k.select(-2, 0).select(-1, 2).unsqueeze(-1).unsqueeze(-1);
  const auto cy = k.select(-2, 1).select(-1, 2).unsqueeze(-1).unsqueeze(-1);
  const auto x = (u - cx) * depth / fx;
  const auto y = (v - cy) * depth / fy;
  return at::stack({x, y, depth.expand_as(x)}, -1);
}

at::Tensor points_in_ref_from_depth(const at::Tensor& depth, const at::Tensor& intrinsics,
                                    const at::Tensor& ref_from_cam) {
  const auto pts = points_in_cam_from_depth(depth, intrinsics);
  auto shape = pts.sizes().vec();
  const int64_t h = depth.size(-2), w = depth.size(-1);
  const auto flat = pts.reshape({-1, h * w, 3});
  // Broadcast ref_from_cam [...,4,4] over the depth's leading dims, then flatten them.
  std::vector<int64_t> lead(depth.sizes().begin(), depth.sizes().end() - 2);
  lead.push_back(4);
  lead.push_back(4);
  const auto t = ref_from_cam.to(pts.scalar_type()).expand(lead).reshape({-1, 4, 4});
  return transform_points(t, flat).reshape(shape);
}

at::Tensor ray_depth(const at::Tensor& points_in_cam) { return points_in_cam.norm(2, -1); }

at::Tensor project_points(const at::Tensor& intrinsics, const at::Tensor& points_in_cam) {
  const auto k = intrinsics.to(points_in_cam.scalar_type());
  const auto uvw = at::matmul(points_in_cam, k.transpose(-1, -2));
  return uvw.narrow(-1, 0, 2) / uvw.narrow(-1, 2, 1);
}

at::Tensor camera_centers(const at::Tensor& cam_from_ref) {
  return translation_of(invert_rigid(to_homogeneous(cam_from_ref)));
}

at::Tensor rig_scale(const at::Tensor& cam_from_ref, int64_t cameras) {
  TORCH_CHECK(cam_from_ref.dim() >= 3 && cam_from_ref.size(-1) == 4,
              "rig_scale: expected cam_from_ref [...,S,4,4] or [...,S,3,4], got ", cam_from_ref.sizes());
  TORCH_CHECK(cameras >= 1 && cam_from_ref.size(-3) % cameras == 0, "rig_scale: ", cam_from_ref.size(-3),
              " views are not whole frames of ", cameras, " cameras");
  if (cameras == 1) return clip_scale(cam_from_ref);
  const auto centres = camera_centers(cam_from_ref.narrow(-3, 1, cameras - 1));  // frame 0, cameras 1..C-1
  const auto scale = centres.norm(2, -1).mean(-1);
  // A clamp here would multiply the targets by ~1000 without a word (coincident centres, or invalid
  // frame-0 poses replaced by the identity): such a clip has no metric scale.
  const double smallest = scale.numel() > 0 ? scale.min().item<double>() : kMinClipScale;
  TORCH_CHECK(!(smallest < kMinClipScale), "rig_scale: degenerate rig: cameras 1..", cameras - 1,
              " at frame 0 are on average ", smallest, " from camera 0 (below ", kMinClipScale,
              "): coincident centres or invalid poses give no metric scale");
  return scale;
}

at::Tensor scale_of(const at::Tensor& cam_from_ref, int64_t cameras, const std::string& reference) {
  TRIG_CHECK(reference == "clip" || reference == "rig", "", "model.prior.scale", "must be clip or rig, got '", reference, "'");
  return reference == "rig" ? rig_scale(cam_from_ref, cameras) : clip_scale(cam_from_ref);
}

at::Tensor clip_scale(const at::Tensor& cam_from_ref) {
  TORCH_CHECK(cam_from_ref.dim() >= 3 && cam_from_ref.size(-1) == 4,
              "clip_scale: expected cam_from_ref [...,S,4,4] or [...,S,3,4], got ", cam_from_ref.sizes());
  const int64_t s = cam_from_ref.size(-3);
  auto batch = cam_from_ref.sizes().vec();
  batch.resize(batch.size() - 3);
  if (s <= 1) return at::ones(batch, cam_from_ref.options());
  const auto centres = camera_centers(cam_from_ref.narrow(-3, 1, s - 1));  // [...,S-1,3]
  return centres.norm(2, -1).mean(-1).clamp_min(kMinClipScale);
}

}  // namespace trig::geometry

namespace trig::geometry {
at::Tensor voxel_downsample_indices(const at::Tensor& points, double voxel) {
  TORCH_CHECK(points.dim() == 2 && points.size(1) == 3, "voxel_downsample_indices: expected [N,3], got ", points.sizes());
  TORCH_CHECK(voxel > 0, "voxel_downsample_indices: voxel must be > 0");
  const int64_t n = points.size(0);
  if (n == 0) return at::empty({0}, at::kLong);
  auto cells = (points.to(at::kDouble) / voxel).floor().to(at::kLong);
  cells = cells - std::get<0>(cells.min(0, true));
  const auto extent = std::get<0>(cells.max(0)) + 1;
  const auto key = (cells.select(1, 0) * extent[1] + cells.select(1, 1)) * extent[2] + cells.select(1, 2);
  // Stable sort by key: the first point of each run is the first in input order.
  const auto order = std::get<1>(at::sort(key, /*stable=*/true, 0, false));
  const auto sorted = key.index_select(0, order);
  auto first = at::ones({n}, at::kBool);
  if (n > 1) first.narrow(0, 1, n - 1).copy_(sorted.narrow(0, 1, n - 1) != sorted.narrow(0, 0, n - 1));
  return std::get<0>(at::sort(order.masked_select(first)));
}
}  // namespace trig::geometry
