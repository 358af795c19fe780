#pragma once
// Reconstruction outputs in common formats:
//  - PLY point clouds: binary little-endian, `x y z` float32 + `red green blue` uint8 per vertex;
//  - camera trajectories in the TUM format: `timestamp tx ty tz qx qy qz qw` per line, the pose of the
//    camera in the world (world_from_cam), timestamps in seconds;
//  - COLMAP text models: cameras.txt (PINHOLE fx fy cx cy), images.txt (cam_from_world as
//    QW QX QY QZ TX TY TZ, then an empty 2-D point line), points3D.txt (id x y z r g b error, no track).
// Every writer is atomic; every reader checks what it parses and names the file and line on errors.

#include <ATen/ATen.h>
#include <Eigen/Core>

#include <filesystem>
#include <string>
#include <vector>

namespace trig::io {

// points [N,3] (any float dtype), colors [N,3] uint8 (or undefined: grey).
void write_ply(const std::filesystem::path& path, const at::Tensor& points, const at::Tensor& colors = {});
struct PointCloud {
  at::Tensor points;  // [N,3] float32
  at::Tensor colors;  // [N,3] uint8 (undefined when the file has none)
};
PointCloud read_ply(const std::filesystem::path& path);

struct TimedPose {
  double timestamp_s = 0;
  Eigen::Matrix4d world_from_cam = Eigen::Matrix4d::Identity();
};
void write_tum_trajectory(const std::filesystem::path& path, const std::vector<TimedPose>& poses);
// The file's comment line and one pose line (17 significant digits), for writers that append.
std::string tum_header();
std::string tum_line(const TimedPose& pose);
std::vector<TimedPose> read_tum_trajectory(const std::filesystem::path& path);

struct ColmapCamera {
  int64_t id = 1;
  int64_t width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
};
struct ColmapImage {
  int64_t id = 1;
  int64_t camera_id = 1;
  std::string name;
  Eigen::Matrix4d cam_from_world = Eigen::Matrix4d::Identity();
};
struct ColmapModel {
  std::vector<ColmapCamera> cameras;
  std::vector<ColmapImage> images;
  at::Tensor points;  // [N,3]
  at::Tensor colors;  // [N,3] uint8
};
// Writes cameras.txt, images.txt and points3D.txt into `dir`.
void write_colmap_text(const std::filesystem::path& dir, const ColmapModel& model);
ColmapModel read_colmap_text(const std::filesystem::path& dir);

}  // namespace trig::io
