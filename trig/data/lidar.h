#pragma once
// LiDAR → sparse depth ground truth (DESIGN §5.3): project points given in a camera's frame (OpenCV
// axes) with its K, keep z ∈ (z_min, z_max) (1, 150 m by default, DVGT's range), and keep per pixel
// the nearest point. A point at continuous pixel coordinates (u, v) = (f_x·x/z + c_x, f_y·y/z + c_y)
// falls into pixel (round(u), round(v)) — the pixel whose index back-projects through it
// (trig/geometry/camera.h's convention).

#include <ATen/ATen.h>
#include <Eigen/Core>

#include <cstdint>

namespace trig::data {

constexpr double kLidarMinDepth = 1.0;    // m
constexpr double kLidarMaxDepth = 150.0;  // m

// points_in_cam [N,3] (any float dtype) -> depth [height, width] float32 metres, 0 = no point.
at::Tensor depth_from_points(const at::Tensor& points_in_cam, const Eigen::Matrix3d& K, int64_t width, int64_t height,
                             double z_min = kLidarMinDepth, double z_max = kLidarMaxDepth);

// Points given in frame b ([N,≥3], any float dtype; the first 3 columns are read), seen by a camera at
// cam_from_b with K of its native width × height, binned straight onto the out_width × out_height
// model-input grid: equal to resize_depth_nearest_valid(depth_from_points(transform_points(cam_from_b,
// points), K, width, height), out_height, out_width) when out ≤ native on both axes (each native
// pixel's point goes to the target pixel holding that pixel's centre, keeping the minimum), in one
// pass without the native-size map. Falls back to that two-step form when out > native.
at::Tensor depth_from_points(const at::Tensor& points_in_b, const Eigen::Matrix4d& cam_from_b, const Eigen::Matrix3d& K,
                             int64_t width, int64_t height, int64_t out_width, int64_t out_height,
                             double z_min = kLidarMinDepth, double z_max = kLidarMaxDepth);

// out[i] = min of values[j] over index[j] == i, +inf where no value lands; size entries, float32.
// Deterministic (min does not depend on the order); an index outside [0, size) is an error.
at::Tensor scatter_min(int64_t size, const at::Tensor& index, const at::Tensor& values);

// Applies a 4×4 cam_from_b to points_in_b [N,3] (float64 math) -> [N,3] float64.
at::Tensor transform_points(const Eigen::Matrix4d& cam_from_b, const at::Tensor& points_in_b);

}  // namespace trig::data
