#pragma once
// Pinhole cameras: depth maps to points, projection, ray depth, and the clip scale.
//
// Pixel convention (VGGT's depth_to_cam_coords_points): the pixel at column u, row v (integer
// indices, no +0.5) back-projects to x = (u − c_x)·d/f_x, y = (v − c_y)·d/f_y, z = d, in OpenCV camera
// axes. `depth` is the camera z (not the ray length); 0 marks "no value".

#include <ATen/ATen.h>

#include <string>

namespace trig::geometry {

// depth [...,H,W], intrinsics [...,3,3] -> points_in_cam [...,H,W,3].
at::Tensor points_in_cam_from_depth(const at::Tensor& depth, const at::Tensor& intrinsics);
// depth [...,H,W], intrinsics [...,3,3], ref_from_cam [...,4,4] -> points_in_ref [...,H,W,3].
at::Tensor points_in_ref_from_depth(const at::Tensor& depth, const at::Tensor& intrinsics,
                                    const at::Tensor& ref_from_cam);
// Length of the viewing ray to each point: ‖points_in_cam‖ over the last dim.
at::Tensor ray_depth(const at::Tensor& points_in_cam);
// points_in_cam [...,N,3] -> pixels [...,N,2] (u, v); z must be > 0 for a meaningful result.
at::Tensor project_points(const at::Tensor& intrinsics, const at::Tensor& points_in_cam);
// Centres of the cameras in the reference frame: −Rᵀt of cam_from_ref [...,4,4] -> [...,3].
at::Tensor camera_centers(const at::Tensor& cam_from_ref);

// The metric scale s of a clip (DESIGN §4.3): cam_from_ref [...,S,4,4] with view 0 the reference
// (t=0,c=0); s = mean over views 1..S−1 of ‖centre‖, clamped to >= 1e-3; s = 1 for S = 1.
// Returns [...] (one scale per clip).
at::Tensor clip_scale(const at::Tensor& cam_from_ref);
constexpr double kMinClipScale = 1e-3;

// The rig scale (docs/learning.md): the mean ‖centre‖ of cameras c = 1..C−1 at frame 0, views
// time-major (s = t·C + c). It depends on the rig only, not on the clip length or the ego speed, so
// normalised depth keeps one distribution across clips; clip_scale when C = 1. Returns [...].
// A rig whose mean baseline is below kMinClipScale (or NaN) is an error, not clamped.
at::Tensor rig_scale(const at::Tensor& cam_from_ref, int64_t cameras);

// "clip" (DESIGN §4.3) or "rig"; anything else is a trig::Error naming the config key.
at::Tensor scale_of(const at::Tensor& cam_from_ref, int64_t cameras, const std::string& reference);

}  // namespace trig::geometry

namespace trig::geometry {
// Indices of one point per occupied voxel of edge `voxel` (the first in input order), sorted;
// deterministic. points [N,3].
at::Tensor voxel_downsample_indices(const at::Tensor& points, double voxel);
}  // namespace trig::geometry
