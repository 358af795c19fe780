#pragma once
// The prepared scene format (DESIGN §5.6): one folder per scene with
//   scene.json                       cameras, intrinsics, ego_from_cam, per-frame world_from_ego and file names
//   images/<CAMERA>/<frame>.jpg|png  8-bit RGB images
//   depth/<CAMERA>/<frame>.png       16-bit depth, metres × 256, 0 = invalid (KITTI's convention)
// scene.json (matrices row-major nested lists, lengths in metres):
//   { "format": "trig-scene", "version": 1, "dataset": "...", "scene": "...",
//     "cameras": [ { "name", "width", "height", "K": 3×3, "ego_from_cam": 4×4 }, ... ],
//     "frames":  [ { "timestamp_us", "world_from_ego": 4×4, "images": [one per camera],
//                    "depth": [one per camera, or null],
//                    "world_from_cam": [4×4 per camera] (optional: each camera's own pose where the
//                    cameras fire at different times, as nuScenes'; absent = world_from_ego·ego_from_cam)
//                  }, ... ] }
// Extra keys are allowed; missing required keys, wrong types, non-finite or non-rigid poses and
// camera-count mismatches are trig::Errors naming the file and the field. Reading a view checks that
// its file exists, decodes, and has the declared size.
// A folder of such scenes (any depth below the root) is the "prepared" reader.

#include <filesystem>
#include <memory>
#include <string>

#include "trig/data/scene.h"

namespace trig::data {

// Parses and validates scene.json (the files it names are not opened).
SceneInfo read_scene_json(const std::filesystem::path& path);
// Writes scene.json for `info` (atomically); the inverse of read_scene_json.
void write_scene_json(const std::filesystem::path& path, const SceneInfo& info);

class PreparedScene : public GridScene {
 public:
  // Opens <dir>/scene.json; with check_files, also verifies that every named file exists.
  static std::shared_ptr<PreparedScene> open(const std::filesystem::path& dir, bool check_files = true);
  // A scene whose description comes from elsewhere (e.g. a rig folder); file names relative to `dir`.
  static std::shared_ptr<PreparedScene> from_info(const std::filesystem::path& dir, SceneInfo info);
  const SceneInfo& info() const override { return info_; }
  at::Tensor image(size_t frame, size_t camera) const override;
  at::Tensor depth(size_t frame, size_t camera) const override;
  const std::filesystem::path& root() const { return root_; }

 protected:
  at::Tensor image_on_grid(size_t frame, size_t camera, int64_t width, int64_t height, bool reduced_decode) const override;
  at::Tensor depth_on_grid(size_t frame, size_t camera, int64_t width, int64_t height) const override;

 private:
  std::filesystem::path root_;
  SceneInfo info_;
};

// Every scene folder (a folder holding scene.json) under `root`, sorted by path.
std::vector<std::filesystem::path> find_prepared_scenes(const std::filesystem::path& root);

struct PreparedWriterOptions {
  std::string image_format = "jpg";  // jpg (OpenCV's default quality 95) | png (lossless)
};

// Writes a scene frame by frame; `finish` writes scene.json. Same inputs give byte-identical files.
class PreparedSceneWriter {
 public:
  // `info` gives dataset, scene and cameras (its frames are ignored).
  PreparedSceneWriter(std::filesystem::path dir, SceneInfo info, PreparedWriterOptions options = {});
  // images: one [3,H,W] float [0,1] (or uint8) per camera at the camera's size; depth: one [H,W]
  // metres per camera, or empty for none; world_from_cam: one pose per camera (its own exposure), or
  // empty when every camera is at world_from_ego.
  void add_frame(int64_t timestamp_us, const Eigen::Matrix4d& world_from_ego, const std::vector<at::Tensor>& images,
                 const std::vector<at::Tensor>& depth = {}, const std::vector<Eigen::Matrix4d>& world_from_cam = {});
  void finish();
  const std::filesystem::path& dir() const { return dir_; }

 private:
  std::filesystem::path dir_;
  SceneInfo info_;
  PreparedWriterOptions options_;
};

}  // namespace trig::data
