#pragma once
// VGGT's camera encoding "absT_quaR_FoV" (9 values per view), exactly as VGGT defines it
// (vggt/utils/pose_enc.py; DESIGN §4.2):
//   [t_x, t_y, t_z, q_x, q_y, q_z, q_w, fov_h, fov_w]
// t and q describe cam_from_ref (OpenCV axes; t is the translation, not the camera centre), q in
// x-y-z-w order with w >= 0; fov_h = 2·atan((H/2)/f_y) (vertical), fov_w = 2·atan((W/2)/f_x).
// Decoding puts the principal point at the exact image centre (W/2, H/2) with zero skew.

#include <ATen/ATen.h>

namespace trig::geometry {

// cam_from_ref [...,3,4] or [...,4,4], intrinsics [...,3,3] (pixels of an H×W image) -> [...,9],
// in the dtype of cam_from_ref.
at::Tensor pose_encoding_from_extrinsics(const at::Tensor& cam_from_ref, const at::Tensor& intrinsics,
                                         int64_t height, int64_t width);

struct DecodedPose {
  at::Tensor cam_from_ref;  // [...,4,4]
  at::Tensor intrinsics;    // [...,3,3]
};

// The inverse; non-unit quaternions are fine (the rotation formula normalises).
DecodedPose extrinsics_from_pose_encoding(const at::Tensor& pose_encoding, int64_t height, int64_t width);

}  // namespace trig::geometry
