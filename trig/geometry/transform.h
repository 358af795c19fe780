#pragma once
// Rigid transforms, rotations and quaternions.
//
// Naming: a transform `a_from_b` maps points in frame b to frame a (x_a = a_from_b · x_b), so
// composition reads like the math: a_from_c = a_from_b · b_from_c (DESIGN §4.2).
// Torch functions are batched over leading dims ([...,4,4], [...,3,3], [...,3], [...,4]) and keep the
// input's dtype and device. Eigen versions serve CPU-side data code (dataset readers).
//
// Quaternions: `wxyz` = scalar first (nuScenes, Waymo, DGP); `xyzw` = scalar last (VGGT's pose
// encoding, SciPy). Both describe the same rotation R (x' = R x), Hamilton convention.

#include <ATen/ATen.h>
#include <Eigen/Core>
#include <Eigen/Geometry>

namespace trig::geometry {

// [...,4,4] from R [...,3,3] and t [...,3].
at::Tensor make_transform(const at::Tensor& rotation, const at::Tensor& translation);
// [...,3,4] -> [...,4,4] (appends 0 0 0 1); a [...,4,4] input is returned unchanged.
at::Tensor to_homogeneous(const at::Tensor& transform);
at::Tensor rotation_of(const at::Tensor& transform);     // [...,3,3]
at::Tensor translation_of(const at::Tensor& transform);  // [...,3]
// Closed-form inverse of a rigid [...,4,4] or [...,3,3|4]: b_from_a from a_from_b = [Rᵀ, −Rᵀt].
at::Tensor invert_rigid(const at::Tensor& a_from_b);
// points_in_a [...,N,3] = a_from_b [...,4,4] applied to points_in_b [...,N,3] (leading dims broadcast).
at::Tensor transform_points(const at::Tensor& a_from_b, const at::Tensor& points_in_b);
// a_from_b = a_from_world · (b_from_world)⁻¹ — the relative pose of two cameras given as cam_from_world.
at::Tensor relative_transform(const at::Tensor& a_from_world, const at::Tensor& b_from_world);

// VGGT's mat_to_quat (PyTorch3D method): R [...,3,3] -> unit quaternion [...,4] in x,y,z,w order
// with w >= 0.
at::Tensor quat_xyzw_from_rotation(const at::Tensor& rotation);
// VGGT's quat_to_mat (PyTorch3D formula, self-normalising: any non-zero q works).
at::Tensor rotation_from_quat_xyzw(const at::Tensor& quat_xyzw);
at::Tensor quat_wxyz_from_rotation(const at::Tensor& rotation);  // w >= 0
at::Tensor rotation_from_quat_wxyz(const at::Tensor& quat_wxyz);
at::Tensor quat_xyzw_to_wxyz(const at::Tensor& quat_xyzw);
at::Tensor quat_wxyz_to_xyzw(const at::Tensor& quat_wxyz);
// Hamilton product a ⊗ b of wxyz quaternions: rotation_from(a⊗b) = rotation_from(a)·rotation_from(b).
at::Tensor quat_multiply_wxyz(const at::Tensor& a, const at::Tensor& b);
// Rotation about a unit axis [...,3] by angle [...] radians (Rodrigues).
at::Tensor rotation_from_axis_angle(const at::Tensor& axis, const at::Tensor& angle);
// Geodesic angle of R [...,3,3] in radians, in [0, π]; of R_a·R_bᵀ for the relative version.
at::Tensor rotation_angle(const at::Tensor& rotation);
at::Tensor relative_rotation_angle(const at::Tensor& rotation_a, const at::Tensor& rotation_b);

// Ego axes. FLU = x forward, y left, z up (nuScenes, Waymo, KITTI's OXTS/velodyne, DDAD); RDF = x right,
// y down, z forward (OpenCV camera axes; DVGT evaluates in an RDF ego frame, DESIGN §4.2).
// p_rdf = rdf_from_flu · p_flu. Returned as float64 [4,4].
at::Tensor rdf_from_flu();
at::Tensor flu_from_rdf();

// ---- Eigen (double) versions for data code -------------------------------------------------------
Eigen::Matrix4d rigid_from_quat_wxyz(const Eigen::Vector4d& quat_wxyz, const Eigen::Vector3d& translation);
Eigen::Matrix4d invert_rigid(const Eigen::Matrix4d& a_from_b);
// True when the top-left 3x3 is a rotation (RᵀR = I and det = +1 within `tolerance`), the bottom row
// is 0 0 0 1 and every entry is finite.
bool is_rigid(const Eigen::Matrix4d& transform, double tolerance = 1e-4);
const Eigen::Matrix4d& rdf_from_flu_eigen();

// Conversions between Eigen and [4,4] float64 CPU tensors.
at::Tensor to_tensor(const Eigen::Matrix4d& m);
Eigen::Matrix4d to_matrix4d(const at::Tensor& t);

}  // namespace trig::geometry
