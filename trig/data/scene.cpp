#include "trig/data/scene.h"

#include <mutex>

#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/geometry/transform.h"

namespace trig::data {

std::string Scene::where(size_t frame, size_t camera) const {
  const auto& i = info();
  std::string cam = camera < i.cameras.size() ? i.cameras[camera].name : std::to_string(camera);
  return i.dataset + "/" + i.scene + "/frame " + std::to_string(frame) + "/" + cam;
}

View Scene::model_view(size_t frame, size_t camera, const ResizeOptions& options) const {
  return to_model_input(image(frame, camera), depth(frame, camera), info().cameras.at(camera).K, options);
}

View GridScene::model_view(size_t frame, size_t camera, const ResizeOptions& options) const {
  const auto& i = info();
  TORCH_CHECK(frame < i.frames.size() && camera < i.cameras.size(), i.dataset, " scene ", i.scene, ": view (", frame, ", ",
              camera, ") out of range (", i.frames.size(), " frames, ", i.cameras.size(), " cameras)");
  const auto& cam = i.cameras[camera];
  const auto [w1, h1] = resized_size(cam.width, cam.height, options);
  at::Tensor img = image_on_grid(frame, camera, w1, h1, options.reduced_decode);
  at::Tensor d = depth_on_grid(frame, camera, w1, h1);
  return finish_model_input(std::move(img), std::move(d), cam.K, cam.width, cam.height, options);
}

Eigen::Matrix4d world_from_cam(const SceneInfo& info, size_t frame, size_t camera) {
  const auto& f = info.frames.at(frame);
  if (!f.world_from_cam.empty()) return f.world_from_cam.at(camera);
  return f.world_from_ego * info.cameras.at(camera).ego_from_cam;
}

at::Tensor world_from_cam(const Clip& clip) {
  if (clip.world_from_cam.defined()) return clip.world_from_cam.to(at::kDouble);
  return at::matmul(clip.world_from_ego.to(at::kDouble).unsqueeze(1), clip.ego_from_cam.to(at::kDouble).unsqueeze(0));
}

at::Tensor cam_from_ref(const Clip& clip) {
  const auto world_from_view = world_from_cam(clip);  // [T,C,4,4]
  const auto world_from_ref = world_from_view[0][0];
  return at::matmul(geometry::invert_rigid(world_from_view), world_from_ref);
}

Batch collate(const std::vector<Clip>& clips) {
  TRIG_CHECK(!clips.empty(), "", "batch", "cannot collate an empty list of clips");
  const auto& first = clips.front();
  std::vector<at::Tensor> images, intrinsics, ego_from_cam, world_from_ego, depth, refs;
  for (const auto& c : clips) {
    TRIG_CHECK(c.images.sizes() == first.images.sizes(), "", "batch",
               "clips of different shapes cannot be batched: ", c.images.sizes(), " vs ", first.images.sizes(), " (",
               c.dataset, "/", c.scene, ")");
    images.push_back(c.images);
    intrinsics.push_back(c.intrinsics);
    ego_from_cam.push_back(c.ego_from_cam);
    world_from_ego.push_back(c.world_from_ego);
    depth.push_back(c.depth);
    refs.push_back(cam_from_ref(c));
  }
  Batch b;
  b.images = at::stack(images);
  b.intrinsics = at::stack(intrinsics);
  b.ego_from_cam = at::stack(ego_from_cam);
  b.world_from_ego = at::stack(world_from_ego);
  b.depth = at::stack(depth);
  b.cam_from_ref = at::stack(refs);
  for (const auto& c : clips) {
    Clip meta;
    meta.dataset = c.dataset;
    meta.scene = c.scene;
    meta.frame_indices = c.frame_indices;
    meta.timestamps_us = c.timestamps_us;
    meta.camera_names = c.camera_names;
    b.clips.push_back(std::move(meta));
  }
  return b;
}

namespace {
std::mutex& registry_mutex() {
  static std::mutex m;
  return m;
}
std::map<std::string, ReaderFactory>& registry() {
  static std::map<std::string, ReaderFactory> r;
  return r;
}
void ensure_builtins() {
  static std::once_flag once;
  std::call_once(once, [] { register_builtin_readers(); });
}
}  // namespace

void register_reader(const std::string& type, ReaderFactory factory) {
  std::lock_guard<std::mutex> lock(registry_mutex());
  registry()[type] = std::move(factory);
}

std::vector<std::string> registered_readers() {
  ensure_builtins();
  std::lock_guard<std::mutex> lock(registry_mutex());
  std::vector<std::string> out;
  for (const auto& [k, v] : registry()) out.push_back(k);
  return out;
}

std::vector<ScenePtr> open_scenes(const ReaderOptions& options) {
  ensure_builtins();
  ReaderFactory factory;
  {
    std::lock_guard<std::mutex> lock(registry_mutex());
    const auto it = registry().find(options.type);
    if (it != registry().end()) factory = it->second;
  }
  if (!factory) {
    const auto known = registered_readers();
    std::string list;
    for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
    const auto near = nearest_key(options.type, known);
    TRIG_FAIL("", "type", "unknown dataset type '", options.type, "'", near.empty() ? "" : "; did you mean '" + near + "'?",
              " (known: ", list, ")");
  }
  return factory(options);
}

}  // namespace trig::data
