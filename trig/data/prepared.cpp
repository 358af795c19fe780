#include "trig/data/prepared.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>

#include "trig/core/error.h"
#include "trig/data/datasets/ddad.h"
#include "trig/data/datasets/kitti.h"
#include "trig/data/datasets/nuscenes.h"
#include "trig/data/datasets/openscene.h"
#include "trig/data/datasets/waymo.h"
#include "trig/geometry/transform.h"
#include "trig/io/json.h"
#include "trig/io/file.h"
#include "trig/io/image.h"

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace trig::data {
namespace {

constexpr const char* kFormat = "trig-scene";
constexpr int kVersion = 1;

const char* kind_of(const json& j) { return io::json_kind(j); }

struct Ctx {
  std::string file;
  const json& require(const json& obj, const char* key, const std::string& where) const {
    TRIG_CHECK(obj.is_object(), file, where, "expected an object, got ", kind_of(obj));
    const auto it = obj.find(key);
    TRIG_CHECK(it != obj.end(), file, where.empty() ? key : where + "." + key, "required key is missing");
    return *it;
  }
  std::string string(const json& obj, const char* key, const std::string& where) const {
    const auto& v = require(obj, key, where);
    TRIG_CHECK(v.is_string(), file, join(where, key), "expected a string, got ", kind_of(v));
    return v.get<std::string>();
  }
  int64_t integer(const json& obj, const char* key, const std::string& where) const {
    return io::json_integer(require(obj, key, where), file, join(where, key));
  }
  template <int R, int C>
  Eigen::Matrix<double, R, C> matrix(const json& v, const std::string& field) const {
    return io::json_matrix(v, R, C, file, field);
  }
  static std::string join(const std::string& where, const char* key) { return where.empty() ? key : where + "." + key; }
};

json to_json(const Eigen::MatrixXd& m) { return io::json_from_matrix(m); }

std::string frame_name(size_t index, const std::string& ext) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06zu.%s", index, ext.c_str());
  return buf;
}

}  // namespace

SceneInfo read_scene_json(const fs::path& path) {
  const Ctx c{path.string()};
  const json j = io::parse_json(io::read_file(path), c.file);
  TRIG_CHECK(j.is_object(), c.file, "", "expected a JSON object, got ", kind_of(j));
  TRIG_CHECK(c.string(j, "format", "") == kFormat, c.file, "format", "expected '", kFormat, "'");
  const int64_t version = c.integer(j, "version", "");
  TRIG_CHECK(version == kVersion, c.file, "version", "unsupported version ", version, " (this build reads ", kVersion, ")");
  SceneInfo info;
  info.dataset = c.string(j, "dataset", "");
  info.scene = c.string(j, "scene", "");
  const auto& cams = c.require(j, "cameras", "");
  TRIG_CHECK(cams.is_array() && !cams.empty(), c.file, "cameras", "expected a non-empty list");
  for (size_t i = 0; i < cams.size(); ++i) {
    const std::string where = "cameras[" + std::to_string(i) + "]";
    CameraInfo cam;
    cam.name = c.string(cams[i], "name", where);
    cam.width = c.integer(cams[i], "width", where);
    cam.height = c.integer(cams[i], "height", where);
    io::check_image_size(cam.width, cam.height, c.file, where);
    cam.K = c.matrix<3, 3>(c.require(cams[i], "K", where), where + ".K");
    TRIG_CHECK(cam.K(0, 0) > 0 && cam.K(1, 1) > 0 && cam.K(2, 2) == 1.0 && cam.K(1, 0) == 0 && cam.K(2, 0) == 0 &&
                   cam.K(2, 1) == 0,
               c.file, where + ".K", "not a pinhole matrix [[fx,s,cx],[0,fy,cy],[0,0,1]] with fx, fy > 0");
    cam.ego_from_cam = c.matrix<4, 4>(c.require(cams[i], "ego_from_cam", where), where + ".ego_from_cam");
    TRIG_CHECK(geometry::is_rigid(cam.ego_from_cam), c.file, where + ".ego_from_cam", "is not a rigid transform");
    for (const auto& other : info.cameras) {
      TRIG_CHECK(other.name != cam.name, c.file, where + ".name", "duplicate camera name '", cam.name, "'");
    }
    info.cameras.push_back(cam);
  }
  const auto& frames = c.require(j, "frames", "");
  TRIG_CHECK(frames.is_array(), c.file, "frames", "expected a list, got ", kind_of(frames));
  const size_t n_cams = info.cameras.size();
  for (size_t i = 0; i < frames.size(); ++i) {
    const std::string where = "frames[" + std::to_string(i) + "]";
    FrameInfo f;
    f.timestamp_us = c.integer(frames[i], "timestamp_us", where);
    f.world_from_ego = c.matrix<4, 4>(c.require(frames[i], "world_from_ego", where), where + ".world_from_ego");
    TRIG_CHECK(geometry::is_rigid(f.world_from_ego), c.file, where + ".world_from_ego", "is not a rigid transform");
    const auto& images = c.require(frames[i], "images", where);
    TRIG_CHECK(images.is_array() && images.size() == n_cams, c.file, where + ".images", "expected one file per camera (",
               n_cams, "), got ", images.is_array() ? std::to_string(images.size()) : std::string(kind_of(images)));
    for (size_t k = 0; k < n_cams; ++k) {
      TRIG_CHECK(images[k].is_string(), c.file, where + ".images[" + std::to_string(k) + "]", "expected a file name");
      f.images.push_back(images[k].get<std::string>());
    }
    const auto it = frames[i].find("depth");
    if (it != frames[i].end() && !it->is_null()) {
      TRIG_CHECK(it->is_array() && it->size() == n_cams, c.file, where + ".depth",
                 "expected one file (or null) per camera (", n_cams, ") or null");
      for (size_t k = 0; k < n_cams; ++k) {
        const auto& d = (*it)[k];
        TRIG_CHECK(d.is_string() || d.is_null(), c.file, where + ".depth[" + std::to_string(k) + "]",
                   "expected a file name or null");
        f.depth.push_back(d.is_null() ? "" : d.get<std::string>());
      }
    }
    const auto views = frames[i].find("world_from_cam");
    if (views != frames[i].end() && !views->is_null()) {
      TRIG_CHECK(views->is_array() && views->size() == n_cams, c.file, where + ".world_from_cam",
                 "expected one 4x4 pose per camera (", n_cams, "), got ",
                 views->is_array() ? std::to_string(views->size()) : std::string(kind_of(*views)));
      for (size_t k = 0; k < n_cams; ++k) {
        const std::string field = where + ".world_from_cam[" + std::to_string(k) + "]";
        f.world_from_cam.push_back(c.matrix<4, 4>((*views)[k], field));
        TRIG_CHECK(geometry::is_rigid(f.world_from_cam.back()), c.file, field, "is not a rigid transform");
      }
    }
    if (!info.frames.empty()) {
      TRIG_CHECK(f.timestamp_us > info.frames.back().timestamp_us, c.file, where + ".timestamp_us",
                 "timestamps must increase");
    }
    info.frames.push_back(std::move(f));
  }
  return info;
}

void write_scene_json(const fs::path& path, const SceneInfo& info) {
  json j;
  j["format"] = kFormat;
  j["version"] = kVersion;
  j["dataset"] = info.dataset;
  j["scene"] = info.scene;
  j["cameras"] = json::array();
  for (const auto& cam : info.cameras) {
    j["cameras"].push_back({{"name", cam.name}, {"width", cam.width}, {"height", cam.height}, {"K", to_json(cam.K)},
                            {"ego_from_cam", to_json(cam.ego_from_cam)}});
  }
  j["frames"] = json::array();
  for (const auto& f : info.frames) {
    json frame = {{"timestamp_us", f.timestamp_us}, {"world_from_ego", to_json(f.world_from_ego)}, {"images", f.images}};
    if (f.depth.empty()) {
      frame["depth"] = nullptr;
    } else {
      json d = json::array();
      for (const auto& name : f.depth) d.push_back(name.empty() ? json(nullptr) : json(name));
      frame["depth"] = d;
    }
    if (!f.world_from_cam.empty()) {
      json views = json::array();
      for (const auto& m : f.world_from_cam) views.push_back(to_json(m));
      frame["world_from_cam"] = views;
    }
    j["frames"].push_back(frame);
  }
  io::write_file_atomic(path, j.dump(1) + "\n");
}

std::shared_ptr<PreparedScene> PreparedScene::open(const fs::path& dir, bool check_files) {
  auto scene = std::shared_ptr<PreparedScene>(new PreparedScene());
  scene->root_ = dir;
  const auto json_path = dir / "scene.json";
  std::error_code ec;
  TRIG_CHECK(fs::exists(json_path, ec), json_path.string(), "", "scene.json not found (is ", dir.string(),
             " a prepared scene folder?)");
  scene->info_ = read_scene_json(json_path);
  if (check_files) {
    for (size_t i = 0; i < scene->info_.frames.size(); ++i) {
      const auto& f = scene->info_.frames[i];
      for (size_t k = 0; k < f.images.size(); ++k) {
        TRIG_CHECK(fs::is_regular_file(dir / f.images[k], ec), json_path.string(),
                   "frames[" + std::to_string(i) + "].images[" + std::to_string(k) + "]", "file not found: ",
                   (dir / f.images[k]).string());
      }
      for (size_t k = 0; k < f.depth.size(); ++k) {
        if (f.depth[k].empty()) continue;
        TRIG_CHECK(fs::is_regular_file(dir / f.depth[k], ec), json_path.string(),
                   "frames[" + std::to_string(i) + "].depth[" + std::to_string(k) + "]", "file not found: ",
                   (dir / f.depth[k]).string());
      }
    }
  }
  return scene;
}

std::shared_ptr<PreparedScene> PreparedScene::from_info(const fs::path& dir, SceneInfo info) {
  auto scene = std::shared_ptr<PreparedScene>(new PreparedScene());
  scene->root_ = dir;
  scene->info_ = std::move(info);
  return scene;
}

at::Tensor PreparedScene::image(size_t frame, size_t camera) const {
  TORCH_CHECK(frame < info_.frames.size() && camera < info_.cameras.size(), "PreparedScene::image: view out of range");
  const auto path = root_ / info_.frames[frame].images[camera];
  auto img = io::read_image_rgb(path);
  const auto& cam = info_.cameras[camera];
  TRIG_CHECK(img.size(1) == cam.height && img.size(2) == cam.width, path.string(), "",
             "image is ", img.size(2), "x", img.size(1), " but scene.json declares ", cam.width, "x", cam.height,
             " for camera ", cam.name);
  return img;
}

at::Tensor PreparedScene::depth(size_t frame, size_t camera) const {
  TORCH_CHECK(frame < info_.frames.size() && camera < info_.cameras.size(), "PreparedScene::depth: view out of range");
  const auto& f = info_.frames[frame];
  if (f.depth.empty() || f.depth[camera].empty()) return {};
  const auto path = root_ / f.depth[camera];
  auto d = io::read_depth_png(path);
  const auto& cam = info_.cameras[camera];
  TRIG_CHECK(d.size(0) == cam.height && d.size(1) == cam.width, path.string(), "", "depth map is ", d.size(1), "x",
             d.size(0), " but scene.json declares ", cam.width, "x", cam.height, " for camera ", cam.name);
  return d;
}

at::Tensor PreparedScene::image_on_grid(size_t frame, size_t camera, int64_t width, int64_t height, bool reduced) const {
  const auto& cam = info_.cameras[camera];
  return io::read_image_rgb_resized(root_ / info_.frames[frame].images[camera], cam.width, cam.height, width, height,
                                    reduced);
}

at::Tensor PreparedScene::depth_on_grid(size_t frame, size_t camera, int64_t width, int64_t height) const {
  at::Tensor d = depth(frame, camera);
  return d.defined() ? resize_depth_nearest_valid(d, height, width) : d;
}

std::vector<fs::path> find_prepared_scenes(const fs::path& root) {
  std::error_code ec;
  TRIG_CHECK(fs::is_directory(root, ec), root.string(), "", "not a folder of prepared scenes");
  std::vector<fs::path> out;
  if (fs::exists(root / "scene.json", ec)) out.push_back(root);
  for (auto it = fs::recursive_directory_iterator(root, ec); it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (ec) break;
    if (it->is_regular_file(ec) && it->path().filename() == "scene.json" && it->path().parent_path() != root) {
      out.push_back(it->path().parent_path());
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

PreparedSceneWriter::PreparedSceneWriter(fs::path dir, SceneInfo info, PreparedWriterOptions options)
    : dir_(std::move(dir)), info_(std::move(info)), options_(std::move(options)) {
  TRIG_CHECK(options_.image_format == "jpg" || options_.image_format == "png", dir_.string(), "image_format",
             "must be jpg or png, got '", options_.image_format, "'");
  TRIG_CHECK(!info_.cameras.empty(), dir_.string(), "cameras", "a scene needs at least one camera");
  info_.frames.clear();
  std::error_code ec;
  fs::create_directories(dir_, ec);
  TRIG_CHECK(!ec, dir_.string(), "", "cannot create the scene folder: ", ec.message());
}

void PreparedSceneWriter::add_frame(int64_t timestamp_us, const Eigen::Matrix4d& world_from_ego,
                                    const std::vector<at::Tensor>& images, const std::vector<at::Tensor>& depth,
                                    const std::vector<Eigen::Matrix4d>& world_from_cam) {
  const size_t n = info_.cameras.size();
  TRIG_CHECK(world_from_cam.empty() || world_from_cam.size() == n, dir_.string(), "world_from_cam",
             "expected one pose per camera (", n, ") or none, got ", world_from_cam.size());
  for (const auto& m : world_from_cam)
    TRIG_CHECK(geometry::is_rigid(m), dir_.string(), "world_from_cam", "is not a rigid transform");
  TRIG_CHECK(images.size() == n, dir_.string(), "images", "expected one image per camera (", n, "), got ", images.size());
  TRIG_CHECK(depth.empty() || depth.size() == n, dir_.string(), "depth", "expected one depth map per camera (", n,
             ") or none, got ", depth.size());
  TRIG_CHECK(geometry::is_rigid(world_from_ego), dir_.string(), "world_from_ego", "is not a rigid transform");
  FrameInfo f;
  f.timestamp_us = timestamp_us;
  f.world_from_ego = world_from_ego;
  f.world_from_cam = world_from_cam;
  const size_t index = info_.frames.size();
  for (size_t k = 0; k < n; ++k) {
    const auto& cam = info_.cameras[k];
    TRIG_CHECK(images[k].dim() == 3 && images[k].size(1) == cam.height && images[k].size(2) == cam.width, dir_.string(),
               "images", "camera ", cam.name, " expects [3,", cam.height, ",", cam.width, "], got ", images[k].sizes());
    const std::string rel = "images/" + cam.name + "/" + frame_name(index, options_.image_format);
    fs::create_directories((dir_ / rel).parent_path());
    io::write_image(dir_ / rel, images[k]);
    f.images.push_back(rel);
    if (!depth.empty()) {
      if (!depth[k].defined()) {
        f.depth.push_back("");
        continue;
      }
      TRIG_CHECK(depth[k].dim() == 2 && depth[k].size(0) == cam.height && depth[k].size(1) == cam.width, dir_.string(),
                 "depth", "camera ", cam.name, " expects [", cam.height, ",", cam.width, "], got ", depth[k].sizes());
      const std::string drel = "depth/" + cam.name + "/" + frame_name(index, "png");
      fs::create_directories((dir_ / drel).parent_path());
      io::write_depth_png(dir_ / drel, depth[k]);
      f.depth.push_back(drel);
    }
  }
  info_.frames.push_back(std::move(f));
}

void PreparedSceneWriter::finish() { write_scene_json(dir_ / "scene.json", info_); }

void register_builtin_readers() {
  register_reader("prepared", [](const ReaderOptions& o) {
    std::vector<ScenePtr> scenes;
    for (const auto& dir : find_prepared_scenes(o.root)) {
      if (o.max_scenes > 0 && static_cast<int64_t>(scenes.size()) >= o.max_scenes) break;
      scenes.push_back(PreparedScene::open(dir));
    }
    TRIG_CHECK(!scenes.empty(), o.root, "", "no prepared scenes (folders with scene.json) found");
    return scenes;
  });
  register_nuscenes_reader();
  register_kitti_reader();
  register_waymo_reader();
  register_ddad_reader();
  register_openscene_reader();
}

}  // namespace trig::data
