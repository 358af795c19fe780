#include "trig/geometry/pose_encoding.h"

#include "trig/geometry/transform.h"

namespace trig::geometry {

at::Tensor pose_encoding_from_extrinsics(const at::Tensor& cam_from_ref, const at::Tensor& intrinsics,
                                         int64_t height, int64_t width) {
  TORCH_CHECK(intrinsics.dim() >= 2 && intrinsics.size(-1) == 3 && intrinsics.size(-2) == 3,
              "pose_encoding_from_extrinsics: intrinsics must be [...,3,3], got ", intrinsics.sizes());
  TORCH_CHECK(height > 0 && width > 0, "pose_encoding_from_extrinsics: image size must be positive");
  const auto extr = to_homogeneous(cam_from_ref);
  const auto quat = quat_xyzw_from_rotation(rotation_of(extr));
  const auto k = intrinsics.to(extr.scalar_type());
  const auto fx = k.select(-2, 0).select(-1, 0);
  const auto fy = k.select(-2, 1).select(-1, 1);
  const auto fov_h = 2 * at::atan((height / 2.0) / fy);
  const auto fov_w = 2 * at::atan((width / 2.0) / fx);
  return at::cat({translation_of(extr), quat, fov_h.unsqueeze(-1), fov_w.unsqueeze(-1)}, -1);
}

DecodedPose extrinsics_from_pose_encoding(const at::Tensor& enc, int64_t height, int64_t width) {
  TORCH_CHECK(enc.size(-1) == 9, "extrinsics_from_pose_encoding: expected [...,9], got ", enc.sizes());
  const auto t = enc.narrow(-1, 0, 3);
  const auto rotation = rotation_from_quat_xyzw(enc.narrow(-1, 3, 4));
  const auto fov_h = enc.select(-1, 7);
  const auto fov_w = enc.select(-1, 8);
  const auto fy = (height / 2.0) / at::tan(fov_h / 2.0);
  const auto fx = (width / 2.0) / at::tan(fov_w / 2.0);
  auto shape = enc.sizes().vec();
  shape.back() = 3;
  shape.push_back(3);
  auto k = at::zeros(shape, enc.options());
  k.select(-2, 0).select(-1, 0).copy_(fx);
  k.select(-2, 1).select(-1, 1).copy_(fy);
  k.select(-2, 0).select(-1, 2).fill_(width / 2.0);
  k.select(-2, 1).select(-1, 2).fill_(height / 2.0);
  k.select(-2, 2).select(-1, 2).fill_(1.0);
  return {make_transform(rotation, t), k};
}

}  // namespace trig::geometry
