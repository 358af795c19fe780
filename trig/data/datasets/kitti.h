#pragma once
// KITTI raw + KITTI depth reader (DESIGN §5.2; reference/datasets.md §2).
//
// One Scene per `_sync` drive: <root>/<date>/<date>_drive_<NNNN>_sync/, with the calibration of its
// date folder (calib_cam_to_cam.txt, calib_velo_to_cam.txt, calib_imu_to_velo.txt). Cameras (DVGT's
// order, both facing forward): image_02 (left colour), image_03 (right colour), rectified, with
// K = P_rect_0N[:, :3] and size S_rect_0N. Camera frames are the rectified camera frames: camera N
// is rectified camera 0 shifted by K⁻¹·P_rect_0N[:, 3] (so projecting a camera-frame point with K
// reproduces the devkit's P_rect_0N · R_rect_00 · T_cam0_velo exactly, depth included).
// The ego frame is the IMU/GPS (OXTS) frame:
//   cam_from_imu = cam_from_rect0 · R_rect_00 · cam0_from_velo · velo_from_imu,  ego_from_cam = inv(cam_from_imu).
// world_from_ego comes from OXTS as the devkit's convertOxtsToPose: Mercator with the scale of the
// drive's first record (frame 0), R = Rz(yaw)·Ry(pitch)·Rx(roll), relative to frame 0's pose (so
// frame 0 is the identity). Frames are sampled from 10 Hz to 2 Hz: every frame_step-th frame, the
// first and last edge_frames frames dropped (DVGT: 5 and 5). Depth ground truth per view: the
// official depth-completion PNG (<depth_root>/{train,val}/<drive>/proj_depth/groundtruth/image_0N/
// <frame>.png, metres × 256) where present, otherwise the frame's velodyne scan projected (z in
// (1,150) m, nearest point per pixel).
//
// ReaderOptions (type "kitti"): root = the KITTI raw folder holding the <date>/ folders; split = a
// drive-list file (e.g. datasets/kitti/splits/val.txt), "" = every drive; max_scenes; extra keys:
//   depth_root   the KITTI depth folder holding train/ and val/ (default: none -> velodyne only)
//   depth        auto (default: official PNG where present, else velodyne) | groundtruth (PNG
//                required) | velodyne (always project the scan)
//   frame_step   default 5 (10 Hz -> 2 Hz);   edge_frames  default 5
//   frames       comma-separated frame numbers instead of the sampling above (e.g. "0,1,2")
//   scenes, exclude, on_missing (error|skip: listed drives that are absent, and frames with a missing
//   image, OXTS record or depth source), check_files (default true)
// Every problem (a calib key that is missing or has too few numbers, an OXTS line with too few
// fields, a velodyne file that is not whole float32 x 4 records, a missing file) is a trig::Error
// naming the file and the field.

#include <array>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "trig/data/scene.h"

namespace trig::data {

// Registers the "kitti" reader type.
void register_kitti_reader();

// image_02, image_03.
const std::vector<std::string>& kitti_camera_names();

// A calib_*.txt file: "key: v1 v2 ..." per line -> the numbers of each key. Lines whose values are
// not all numbers (calib_time) are kept as text only; asking for them as numbers is an error.
class KittiCalibFile {
 public:
  explicit KittiCalibFile(const std::filesystem::path& path);
  // Exactly `count` numbers under `key`; errors name the file and key.
  std::vector<double> numbers(const std::string& key, size_t count) const;
  const std::string& file() const { return file_; }

 private:
  std::string file_;
  std::map<std::string, std::string> values_;
};

// The calibration of one recording date, for the colour cameras (index 0 = image_02, 1 = image_03).
struct KittiCalibration {
  std::array<Eigen::Matrix<double, 3, 4>, 2> P_rect;
  std::array<Eigen::Matrix3d, 2> K;           // P_rect[:, :3]
  std::array<int64_t, 2> width{}, height{};   // S_rect_0N
  Eigen::Matrix3d R_rect_00;
  Eigen::Matrix4d cam0_from_velo;             // calib_velo_to_cam (unrectified camera 0)
  Eigen::Matrix4d velo_from_imu;              // calib_imu_to_velo
  std::array<Eigen::Matrix4d, 2> cam_from_velo;  // rectified camera N
  std::array<Eigen::Matrix4d, 2> cam_from_imu;
};
// Reads <date_dir>/calib_cam_to_cam.txt, calib_velo_to_cam.txt and calib_imu_to_velo.txt.
KittiCalibration read_kitti_calibration(const std::filesystem::path& date_dir);

// One oxts/data/<frame>.txt: 30 numbers (lat lon alt roll pitch yaw vn ve vf vl vu ax ay az af al au
// wx wy wz wf wl wu pos_accuracy vel_accuracy navstat numsats posmode velmode orimode).
struct OxtsPacket {
  std::array<double, 30> values{};
  double lat() const { return values[0]; }
  double lon() const { return values[1]; }
  double alt() const { return values[2]; }
  double roll() const { return values[3]; }
  double pitch() const { return values[4]; }
  double yaw() const { return values[5]; }
  double vf() const { return values[8]; }
};
OxtsPacket read_oxts_packet(const std::filesystem::path& path);

// The devkit's Mercator pose of the IMU: t = (scale·lon·π·er/180, scale·er·ln(tan((90+lat)·π/360)),
// alt), er = 6378137 m, R = Rz(yaw)·Ry(pitch)·Rx(roll).
Eigen::Matrix4d oxts_mercator_pose(const OxtsPacket& packet, double scale);
// convertOxtsToPose: scale = cos(lat of packets[0]), poses relative to packets[0]'s (so
// result[0] = identity).
std::vector<Eigen::Matrix4d> oxts_poses(const std::vector<OxtsPacket>& packets);

// timestamps.txt ("YYYY-MM-DD HH:MM:SS.nnnnnnnnn" per line) -> microseconds since the epoch (UTC).
std::vector<int64_t> read_kitti_timestamps(const std::filesystem::path& path);

// A velodyne .bin: little-endian float32 x y z reflectance -> [N,4] float32.
at::Tensor read_kitti_velodyne(const std::filesystem::path& path);
// The scan projected into colour camera `camera` (0 = image_02, 1 = image_03) at S_rect size.
at::Tensor kitti_velodyne_depth(const std::filesystem::path& bin, const KittiCalibration& calib, size_t camera);

class KittiScene : public GridScene {
 public:
  const SceneInfo& info() const override { return info_; }
  at::Tensor image(size_t frame, size_t camera) const override;
  // The official PNG where present, else the velodyne projection (see `depth` above).
  at::Tensor depth(size_t frame, size_t camera) const override;

  const KittiCalibration& calibration() const { return calib_; }
  int64_t frame_number(size_t frame) const { return frames_.at(frame).number; }
  // The depth source of a view: a groundtruth PNG or a velodyne .bin.
  const std::filesystem::path& depth_source(size_t frame, size_t camera) const;
  bool has_official_depth(size_t frame, size_t camera) const;

 protected:
  at::Tensor image_on_grid(size_t frame, size_t camera, int64_t width, int64_t height, bool reduced_decode) const override;
  at::Tensor depth_on_grid(size_t frame, size_t camera, int64_t width, int64_t height) const override;

 private:
  friend std::vector<std::shared_ptr<KittiScene>> open_kitti(const ReaderOptions& options);
  struct Frame {
    int64_t number = 0;
    std::array<std::filesystem::path, 2> images, depth;
    std::array<bool, 2> official{};
  };
  SceneInfo info_;
  KittiCalibration calib_;
  std::vector<Frame> frames_;
};

// Opens the drives selected by `options`, sorted by name.
std::vector<std::shared_ptr<KittiScene>> open_kitti(const ReaderOptions& options);

}  // namespace trig::data
