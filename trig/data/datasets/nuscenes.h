#pragma once
// nuScenes v1.0 reader (DESIGN §5.2; reference/datasets.md §1).
//
// Reads the JSON tables of <root>/<version>/ (scene, sample, sample_data, calibrated_sensor,
// ego_pose, sensor; log when present), walks each scene's keyframes (scene.first_sample_token ->
// sample.next, 2 Hz) and yields one Scene per scene with the six cameras in DVGT's order
//   CAM_FRONT, CAM_FRONT_RIGHT, CAM_FRONT_LEFT, CAM_BACK, CAM_BACK_RIGHT, CAM_BACK_LEFT
// (view 0 = front). Per camera: K = calibrated_sensor.camera_intrinsic (images are undistorted,
// 1600x900), ego_from_cam = calibrated_sensor (translation, rotation wxyz). Per frame:
// timestamp_us and world_from_ego = ego_pose of the CAM_FRONT keyframe sample_data (each sensor has
// its own ego pose; the exact per-view pose is world_from_cam() / ego_from_cam_at()). Depth ground
// truth is the LIDAR_TOP keyframe sweep projected with the exact chain
//   cam_from_lidar = inv(ego_from_cam) · inv(world_from_ego_cam) · world_from_ego_lidar · ego_from_lidar
// (z in (1,150) m, nearest point per pixel), computed on demand by depth().
//
// ReaderOptions (type "nuscenes"): root = the dataroot holding v1.0-*/, samples/ and sweeps/;
// split = a scene-list file ("" = every scene of the version), e.g. datasets/nuscenes/splits/val.txt;
// max_scenes; extra keys (unknown keys are errors):
//   version               table folder, e.g. "v1.0-trainval"; default: the only v1.0-* folder in root
//   scenes                comma-separated scene names (instead of / in addition to split)
//   exclude               scene-list file(s), comma-separated, of scenes to drop (val.txt on trainval = train)
//   on_missing            "error" (default) or "skip": what to do with a listed scene that is absent
//   check_files           "true" (default): every image and LiDAR file must exist at open
//   allow_trimmed_tables  "false" (default). "true" accepts hand-trimmed tables (the fixture in
//                         shared/fixtures): scenes without first_sample_token get their samples by
//                         scene_token in timestamp order, and nbr_samples is not checked.
// Every problem (missing table, key, token, keyframe; wrong JSON type; non-unit quaternion; a
// .pcd.bin whose size is not a multiple of 20 bytes) is a trig::Error naming the file and field.

#include <filesystem>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "trig/data/scene.h"

namespace trig::data {

// Registers the "nuscenes" reader type.
void register_nuscenes_reader();

// Camera order of the nuScenes scenes (DVGT's, view 0 = front).
const std::vector<std::string>& nuscenes_camera_names();

class NuScenesScene : public GridScene {
 public:
  const SceneInfo& info() const override { return info_; }
  at::Tensor image(size_t frame, size_t camera) const override;
  // [H,W] float32 metres from the frame's LIDAR_TOP sweep.
  at::Tensor depth(size_t frame, size_t camera) const override;
  // Resized while decoding; the sweep binned straight onto the input grid.

  // The camera's exact pose at its own exposure: world_from_ego(camera's ego pose) · ego_from_cam.
  const Eigen::Matrix4d& world_from_cam(size_t frame, size_t camera) const;
  // Per-frame ego_from_cam override: inv(info().frames[frame].world_from_ego) · world_from_cam, so
  // that world_from_ego · ego_from_cam_at reproduces the exact camera pose (differs from
  // info().cameras[camera].ego_from_cam by the ego motion between CAM_FRONT's and this camera's
  // exposure, up to ~0.4 m).
  Eigen::Matrix4d ego_from_cam_at(size_t frame, size_t camera) const;
  // LiDAR (LIDAR_TOP sensor frame) -> camera, with both ego poses (see the header comment).
  const Eigen::Matrix4d& cam_from_lidar(size_t frame, size_t camera) const;
  const std::filesystem::path& lidar_path(size_t frame) const;
  const std::filesystem::path& image_path(size_t frame, size_t camera) const;
  // Tokens, for cross-checks with the devkit: the sample of a frame, the sample_data of a view.
  const std::string& sample_token(size_t frame) const;
  const std::string& sample_data_token(size_t frame, size_t camera) const;

 protected:
  at::Tensor image_on_grid(size_t frame, size_t camera, int64_t width, int64_t height, bool reduced_decode) const override;
  at::Tensor depth_on_grid(size_t frame, size_t camera, int64_t width, int64_t height) const override;

 private:
  friend std::vector<std::shared_ptr<NuScenesScene>> open_nuscenes(const ReaderOptions& options);
  struct CameraView {
    std::filesystem::path image;
    std::string sample_data_token;
    Eigen::Matrix4d world_from_cam, cam_from_lidar;
  };
  struct Frame {
    std::string sample_token;
    std::filesystem::path lidar;
    std::vector<CameraView> views;
  };
  SceneInfo info_;
  std::vector<Frame> frames_;
};

// Opens the scenes selected by `options` (type is ignored), in the order of scene.json.
std::vector<std::shared_ptr<NuScenesScene>> open_nuscenes(const ReaderOptions& options);

// A LIDAR_TOP .pcd.bin: little-endian float32 x y z intensity ring -> [N,5] float32. A size that is
// not a multiple of 20 bytes is a trig::Error naming the file.
at::Tensor read_nuscenes_lidar(const std::filesystem::path& path);

}  // namespace trig::data
