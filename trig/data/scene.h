#pragma once
// Scenes and clips, independent of the dataset (DESIGN §5.1–5.2).
//
// A scene has cameras (name, native image size, pinhole K in pixels of that size, ego_from_cam) and
// frames (timestamp, world_from_ego, and per camera an image and optionally a depth source), loaded
// lazily. A view's pose comes from one function, world_from_cam(info, frame, camera): the camera's own
// pose where the reader has one (nuScenes: each camera's ego pose at its own exposure, tens of ms
// apart), else world_from_ego · ego_from_cam. world_from_ego is then the reference camera's (camera 0). Camera frames are OpenCV (x right, y down, z forward); poses are `a_from_b` 4×4 (DESIGN
// §4.2), stored in double precision because world coordinates can be kilometres from the origin.
//
// A clip is T frames × C cameras of one scene, resized to the model input:
//   images [T,C,3,H,W] float32 in [0,1], intrinsics [T,C,3,3] float64 (of the H×W input),
//   ego_from_cam [C,4,4] float64, world_from_ego [T,4,4] float64, depth [T,C,H,W] float32 metres
//   (camera z, 0 = no ground truth), world_from_cam [T,C,4,4] float64 (each view's own pose; undefined
//   = world_from_ego · ego_from_cam, for clips built by hand).

#include <ATen/ATen.h>
#include <Eigen/Core>

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "trig/data/transforms.h"

namespace trig::data {

struct CameraInfo {
  std::string name;
  int64_t width = 0, height = 0;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  Eigen::Matrix4d ego_from_cam = Eigen::Matrix4d::Identity();
};

struct FrameInfo {
  int64_t timestamp_us = 0;
  Eigen::Matrix4d world_from_ego = Eigen::Matrix4d::Identity();
  std::vector<std::string> images;  // one per camera (relative to the scene root for prepared scenes)
  std::vector<std::string> depth;   // one per camera, "" = no depth; empty = none for the frame
  // One per camera where the cameras fire at different times (each view's own pose); empty = every
  // camera at world_from_ego. Read it through world_from_cam() below.
  std::vector<Eigen::Matrix4d> world_from_cam;
};

struct SceneInfo {
  std::string dataset;
  std::string scene;
  std::vector<CameraInfo> cameras;
  std::vector<FrameInfo> frames;
};

// The pose of view (frame, camera): frames[frame].world_from_cam[camera] where given, else
// frames[frame].world_from_ego · cameras[camera].ego_from_cam. Every pose of a view (prior, targets,
// stream placement, drive ground truth) is read here.
Eigen::Matrix4d world_from_cam(const SceneInfo& info, size_t frame, size_t camera);

// A scene whose images and depth are read on demand (thread-safe: const methods may be called from
// several loader threads at once).
class Scene {
 public:
  virtual ~Scene() = default;
  virtual const SceneInfo& info() const = 0;
  // [3,H,W] float32 in [0,1] at the camera's declared size; trig::Error naming the file otherwise.
  virtual at::Tensor image(size_t frame, size_t camera) const = 0;
  // [H,W] float32 metres (0 = none), or an undefined tensor when this view has no depth.
  virtual at::Tensor depth(size_t frame, size_t camera) const = 0;
  // The view as the model sees it (DESIGN §5.4): to_model_input(image(), depth(), K). GridScene's
  // readers produce it without the native-size float image.
  virtual View model_view(size_t frame, size_t camera, const ResizeOptions& options) const;
  // "dataset/scene/frame k/camera" for error messages.
  std::string where(size_t frame, size_t camera) const;
};
using ScenePtr = std::shared_ptr<const Scene>;

// A reader's scene whose model view is built on the input grid directly: the camera's declared size
// gives the grid (resized_size), the two hooks fill it, and finish_model_input scales K and crops or
// pads. The readers resize while decoding (io::read_image_rgb_resized) and bin LiDAR points straight
// onto the grid; the result stays within the bounds the readers' pixel tests hold against
// Scene::model_view (image mean < 1, max < 16 8-bit levels; depth identical).
class GridScene : public Scene {
 public:
  View model_view(size_t frame, size_t camera, const ResizeOptions& options) const final;

 protected:
  // [3,height,width] float32 in [0,1]: the view's image resized from the camera's declared size.
  virtual at::Tensor image_on_grid(size_t frame, size_t camera, int64_t width, int64_t height, bool reduced_decode) const = 0;
  // [height,width] float32 metres on the same grid, or an undefined tensor when the view has no depth.
  virtual at::Tensor depth_on_grid(size_t frame, size_t camera, int64_t width, int64_t height) const = 0;
};

struct Clip {
  at::Tensor images, intrinsics, ego_from_cam, world_from_ego, depth;
  at::Tensor world_from_cam;  // [T,C,4,4] or undefined: read it through world_from_cam(clip)
  std::string dataset, scene;
  std::vector<int64_t> frame_indices;  // into the scene's frames
  std::vector<int64_t> timestamps_us;
  std::vector<std::string> camera_names;
  int64_t frames() const { return images.size(0); }
  int64_t cameras() const { return images.size(1); }
};

// [T,C,4,4] float64: clip.world_from_cam where defined, else world_from_ego[t] · ego_from_cam[c].
at::Tensor world_from_cam(const Clip& clip);

// cam_from_ref [T,C,4,4] float64 with the reference = camera 0 at frame 0 (DESIGN §4.2):
// cam_from_ref[t][c] = world_from_cam[t][c]⁻¹ · world_from_cam[0][0].
at::Tensor cam_from_ref(const Clip& clip);

// Stacks clips of equal T, C, H, W into one batch (a leading B dimension on every tensor).
struct Batch {
  at::Tensor images, intrinsics, ego_from_cam, world_from_ego, depth, cam_from_ref;
  std::vector<Clip> clips;  // the per-clip metadata (tensors not duplicated)
};
Batch collate(const std::vector<Clip>& clips);

// Dataset readers, keyed by the config's `type:`. A reader turns a root folder (plus reader-specific
// options) into scenes.
struct ReaderOptions {
  std::string type;  // "prepared", "nuscenes", ...
  std::string root;
  std::string split;  // reader-specific split name or list file; "" = all
  int64_t max_scenes = 0;  // 0 = all
  std::map<std::string, std::string> extra;  // reader-specific settings
};
using ReaderFactory = std::function<std::vector<ScenePtr>(const ReaderOptions&)>;

void register_reader(const std::string& type, ReaderFactory factory);
// Registers the readers this library ships ("prepared", and the native dataset readers); called
// once, automatically, before the registry is first used.
void register_builtin_readers();
std::vector<std::string> registered_readers();
// trig::Error naming the type and the nearest registered one when unknown.
std::vector<ScenePtr> open_scenes(const ReaderOptions& options);

}  // namespace trig::data
