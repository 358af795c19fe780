#include "trig/data/datasets/nuscenes.h"
#include "trig/data/datasets/reader_support.h"

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <unordered_map>
#include <unordered_set>

#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/core/profiling.h"
#include "trig/data/lidar.h"
#include "trig/geometry/transform.h"
#include "trig/io/json.h"
#include "trig/io/file.h"
#include "trig/io/image.h"

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace trig::data {


// ---- nuScenes ------------------------------------------------------------------------------------
namespace {

using reader_support::ExtraOptions;
using reader_support::SceneSelection;

const char* kind_of(const json& j) { return io::json_kind(j); }

// One record (JSON object) of a table, with typed getters whose errors name file, index and key.
class Record {
 public:
  Record(const json& j, const std::string& file, size_t index) : j_(j), file_(file), index_(index) {}
  std::string field(const char* key) const { return "[" + std::to_string(index_) + "]." + key; }
  bool has(const char* key) const { return j_.contains(key); }
  const json& require(const char* key) const {
    const auto it = j_.find(key);
    TRIG_CHECK(it != j_.end(), file_, field(key), "required key is missing");
    return *it;
  }
  std::string str(const char* key) const {
    const auto& v = require(key);
    TRIG_CHECK(v.is_string(), file_, field(key), "expected a string, got ", kind_of(v));
    return v.get<std::string>();
  }
  int64_t integer(const char* key) const {
    return io::json_integer(require(key), file_, field(key));
  }
  bool boolean(const char* key) const {
    const auto& v = require(key);
    TRIG_CHECK(v.is_boolean(), file_, field(key), "expected a boolean, got ", kind_of(v));
    return v.get<bool>();
  }
  double number(const json& v, const std::string& where) const {
    TRIG_CHECK(v.is_number(), file_, where, "expected a number, got ", kind_of(v));
    const double d = v.get<double>();
    TRIG_CHECK(std::isfinite(d), file_, where, "is not finite");
    return d;
  }
  template <int N>
  Eigen::Matrix<double, N, 1> vec(const char* key) const {
    const auto& v = require(key);
    TRIG_CHECK(v.is_array() && v.size() == N, file_, field(key), "expected a list of ", N, " numbers, got ",
               v.is_array() ? std::to_string(v.size()) + " items" : std::string(kind_of(v)));
    Eigen::Matrix<double, N, 1> out;
    for (int i = 0; i < N; ++i) out[i] = number(v[i], field(key) + "[" + std::to_string(i) + "]");
    return out;
  }
  // rotation (w, x, y, z) + translation -> a_from_b.
  Eigen::Matrix4d pose(const char* rotation_key, const char* translation_key) const {
    const Eigen::Vector4d q = vec<4>(rotation_key);
    TRIG_CHECK(std::abs(q.norm() - 1.0) < 1e-3, file_, field(rotation_key), "is not a unit quaternion (norm ", q.norm(),
               ")");
    return geometry::rigid_from_quat_wxyz(q, vec<3>(translation_key));
  }
  // A 3x3 list of rows, or an empty list (non-camera sensors) -> nullopt-like flag.
  bool intrinsic(const char* key, Eigen::Matrix3d& K) const {
    const auto& v = require(key);
    TRIG_CHECK(v.is_array(), file_, field(key), "expected a 3x3 list of rows or [], got ", kind_of(v));
    if (v.empty()) return false;
    TRIG_CHECK(v.size() == 3, file_, field(key), "expected 3 rows, got ", v.size());
    for (int r = 0; r < 3; ++r) {
      TRIG_CHECK(v[r].is_array() && v[r].size() == 3, file_, field(key), "row ", r, " must be a list of 3 numbers");
      for (int c = 0; c < 3; ++c) K(r, c) = number(v[r][c], field(key));
    }
    TRIG_CHECK(K(0, 0) > 0 && K(1, 1) > 0 && K(1, 0) == 0 && K(2, 0) == 0 && K(2, 1) == 0 && K(2, 2) == 1, file_,
               field(key), "not a pinhole matrix [[fx,s,cx],[0,fy,cy],[0,0,1]] with fx, fy > 0");
    return true;
  }
  const std::string& file() const { return file_; }

 private:
  const json& j_;
  const std::string& file_;
  size_t index_;
};

// Streams a table (a JSON list of objects) record by record without keeping the document: `fn`
// receives each record and the record is discarded afterwards (tables of v1.0-trainval are
// hundreds of MB).
template <class Fn>
void for_each_record(const fs::path& path, Fn&& fn) {
  const std::string file = path.string();
  std::error_code ec;
  TRIG_CHECK(fs::is_regular_file(path, ec), file, "", "table not found");
  const io::MappedFile map(path);
  size_t index = 0;
  auto callback = [&](int depth, json::parse_event_t event, json& parsed) -> bool {
    using E = json::parse_event_t;
    io::check_json_depth(depth, event, file);
    if (depth == 0) {
      TRIG_CHECK(event != E::object_start && event != E::value, file, "", "expected a JSON list of records, got ",
                 event == E::object_start ? "an object" : kind_of(parsed));
      return true;
    }
    if (depth == 1) {
      TRIG_CHECK(event != E::array_start && event != E::value, file, "[" + std::to_string(index) + "]",
                 "expected an object, got ", event == E::array_start ? "a list" : kind_of(parsed));
      if (event == E::object_end) {
        fn(Record(parsed, file, index));
        ++index;
        return false;  // drop the record from the (otherwise empty) document
      }
    }
    return true;
  };
  try {
    const char* begin = reinterpret_cast<const char*>(map.data());
    const json rest = json::parse(begin, begin + map.size(), callback);  // every record was dropped
    (void)rest;
  } catch (const json::exception& e) {
    TRIG_FAIL(file, "", "not valid JSON: ", e.what());
  }
}

struct CalibratedSensor {
  std::string channel, modality;
  Eigen::Matrix4d ego_from_sensor;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  bool has_K = false;
  size_t index = 0;
};
struct SampleData {
  std::string token, sample_token, ego_pose_token, calibrated_sensor_token, channel, filename;
  int64_t timestamp = 0, width = 0, height = 0;
  size_t index = 0;
};
struct Sample {
  std::string token, scene_token, next;
  int64_t timestamp = 0;
  bool has_next = false;
  size_t index = 0;
};
struct SceneRecord {
  std::string token, name, log_token, first_sample_token;
  int64_t nbr_samples = 0;
  bool has_first = false;
  size_t index = 0;
};
struct EgoPose {
  Eigen::Matrix4d world_from_ego;
  int64_t timestamp = 0;
  size_t index = 0;
};

const std::string kLidar = "LIDAR_TOP";

std::string detect_version(const fs::path& root) {
  std::vector<std::string> found;
  std::error_code ec;
  for (auto it = fs::directory_iterator(root, ec); !ec && it != fs::directory_iterator(); it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (it->is_directory(ec) && name.rfind("v1.0-", 0) == 0) found.push_back(name);
  }
  std::sort(found.begin(), found.end());
  TRIG_CHECK(!found.empty(), root.string(), "version", "no v1.0-* table folder found (is this the nuScenes dataroot?)");
  std::string list;
  for (const auto& f : found) list += (list.empty() ? "" : ", ") + f;
  TRIG_CHECK(found.size() == 1, root.string(), "version", "several table folders found (", list,
             "); set the reader option version to one of them");
  return found.front();
}

}  // namespace

const std::vector<std::string>& nuscenes_camera_names() {
  static const std::vector<std::string> names = {"CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT",
                                                 "CAM_BACK",  "CAM_BACK_RIGHT",  "CAM_BACK_LEFT"};
  return names;
}

at::Tensor read_nuscenes_lidar(const fs::path& path) {
  StageTimer timer(Stage::kRead);
  static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "the LiDAR readers assume a little-endian host");
  const std::string file = path.string();
  const io::MappedFile map(path);
  TRIG_CHECK(map.size() > 0, file, "", "empty LiDAR file (expected x y z intensity ring float32 records)");
  TRIG_CHECK(map.size() % 20 == 0, file, "", "size ", map.size(),
             " bytes is not a multiple of 20 (5 float32 per point: x y z intensity ring); truncated or not a nuScenes .pcd.bin");
  const int64_t n = static_cast<int64_t>(map.size() / 20);
  auto out = at::empty({n, 5}, at::kFloat);
  std::memcpy(out.data_ptr<float>(), map.data(), map.size());
  return out;
}

std::vector<std::shared_ptr<NuScenesScene>> open_nuscenes(const ReaderOptions& options) {
  const fs::path root = options.root;
  std::error_code ec;
  TRIG_CHECK(!options.root.empty() && fs::is_directory(root, ec), options.root, "root",
             "not a folder (expected the nuScenes dataroot holding v1.0-*/ and samples/)");
  ExtraOptions extra(options, "nuscenes");
  std::string version = extra.get_string("version", "");
  if (version.empty()) version = detect_version(root);
  const bool check_files = extra.get_bool("check_files", true);
  const bool trimmed = extra.get_bool("allow_trimmed_tables", false);
  const SceneSelection selection = SceneSelection::parse(options, extra, "nuscenes");
  extra.finish();
  const fs::path tables = root / version;
  TRIG_CHECK(fs::is_directory(tables, ec), tables.string(), "version", "table folder not found");
  const auto table = [&](const char* name) { return tables / (std::string(name) + ".json"); };

  // sensor, calibrated_sensor.
  std::unordered_map<std::string, std::pair<std::string, std::string>> sensors;  // token -> channel, modality
  for_each_record(table("sensor"), [&](const Record& r) {
    sensors[r.str("token")] = {r.str("channel"), r.str("modality")};
  });
  std::set<std::string> needed_channels(nuscenes_camera_names().begin(), nuscenes_camera_names().end());
  needed_channels.insert(kLidar);
  std::unordered_map<std::string, CalibratedSensor> calibrated;
  {
    size_t index = 0;
    const std::string file = table("calibrated_sensor").string();
    for_each_record(table("calibrated_sensor"), [&](const Record& r) {
      CalibratedSensor c;
      c.index = index++;
      const std::string sensor = r.str("sensor_token");
      const auto it = sensors.find(sensor);
      TRIG_CHECK(it != sensors.end(), file, r.field("sensor_token"), "unknown sensor token '", sensor, "'");
      c.channel = it->second.first;
      c.modality = it->second.second;
      c.ego_from_sensor = r.pose("rotation", "translation");
      c.has_K = r.intrinsic("camera_intrinsic", c.K);
      calibrated[r.str("token")] = c;
    });
  }

  // scene, sample: which samples belong to the selected scenes, in order.
  std::vector<SceneRecord> scene_records;
  {
    size_t index = 0;
    std::set<std::string> names;
    const std::string file = table("scene").string();
    for_each_record(table("scene"), [&](const Record& r) {
      SceneRecord s;
      s.index = index++;
      s.token = r.str("token");
      s.name = r.str("name");
      s.log_token = r.str("log_token");
      s.has_first = r.has("first_sample_token") || !trimmed;
      if (s.has_first) s.first_sample_token = r.str("first_sample_token");
      s.nbr_samples = r.has("nbr_samples") || !trimmed ? r.integer("nbr_samples") : 0;
      TRIG_CHECK(names.insert(s.name).second, file, r.field("name"), "duplicate scene name '", s.name, "'");
      scene_records.push_back(std::move(s));
    });
  }
  std::vector<std::string> available;
  for (const auto& s : scene_records) available.push_back(s.name);
  const std::vector<std::string> chosen = selection.select(available);
  std::unordered_set<std::string> chosen_tokens;
  for (const auto& s : scene_records) {
    if (std::find(chosen.begin(), chosen.end(), s.name) != chosen.end()) chosen_tokens.insert(s.token);
  }
  std::unordered_map<std::string, Sample> samples;
  std::unordered_map<std::string, std::vector<std::string>> samples_of_scene;  // trimmed tables only
  {
    size_t index = 0;
    const std::string file = table("sample").string();
    for_each_record(table("sample"), [&](const Record& r) {
      Sample s;
      s.index = index++;
      s.scene_token = r.str("scene_token");
      if (chosen_tokens.count(s.scene_token) == 0) return;
      s.token = r.str("token");
      s.timestamp = r.integer("timestamp");
      s.has_next = r.has("next") || !trimmed;
      if (s.has_next) s.next = r.str("next");
      samples_of_scene[s.scene_token].push_back(s.token);
      TRIG_CHECK(samples.emplace(s.token, s).second, file, r.field("token"), "duplicate sample token '", s.token, "'");
    });
  }

  // sample_data: the keyframes of the needed channels of the chosen samples.
  std::unordered_map<std::string, std::vector<SampleData>> data_of_sample;
  std::unordered_set<std::string> needed_poses;
  {
    size_t index = 0;
    const std::string file = table("sample_data").string();
    for_each_record(table("sample_data"), [&](const Record& r) {
      const size_t i = index++;
      if (!r.boolean("is_key_frame")) return;
      const std::string sample = r.str("sample_token");
      if (samples.count(sample) == 0) return;
      SampleData d;
      d.index = i;
      d.sample_token = sample;
      d.calibrated_sensor_token = r.str("calibrated_sensor_token");
      const auto it = calibrated.find(d.calibrated_sensor_token);
      TRIG_CHECK(it != calibrated.end(), file, r.field("calibrated_sensor_token"), "unknown calibrated_sensor token '",
                 d.calibrated_sensor_token, "'");
      d.channel = it->second.channel;
      if (needed_channels.count(d.channel) == 0) return;
      d.token = r.str("token");
      d.ego_pose_token = r.str("ego_pose_token");
      d.timestamp = r.integer("timestamp");
      d.filename = r.str("filename");
      TRIG_CHECK(!d.filename.empty(), file, r.field("filename"), "is empty");
      if (d.channel != kLidar) {
        d.width = r.integer("width");
        d.height = r.integer("height");
        io::check_image_size(d.width, d.height, file, r.field("width"));
        TRIG_CHECK(it->second.has_K, table("calibrated_sensor").string(),
                   "[" + std::to_string(it->second.index) + "].camera_intrinsic", "camera ", d.channel,
                   " has no intrinsic matrix");
      }
      needed_poses.insert(d.ego_pose_token);
      data_of_sample[sample].push_back(std::move(d));
    });
  }
  std::unordered_map<std::string, EgoPose> poses;
  {
    size_t index = 0;
    for_each_record(table("ego_pose"), [&](const Record& r) {
      const size_t i = index++;
      const std::string token = r.str("token");
      if (needed_poses.count(token) == 0) return;
      EgoPose p;
      p.index = i;
      p.timestamp = r.integer("timestamp");
      p.world_from_ego = r.pose("rotation", "translation");
      poses[token] = p;
    });
  }
  if (fs::exists(table("log"), ec)) {
    std::unordered_set<std::string> logs;
    for_each_record(table("log"), [&](const Record& r) {
      r.str("logfile");
      logs.insert(r.str("token"));
    });
    for (const auto& s : scene_records) {
      if (chosen_tokens.count(s.token) == 0) continue;
      TRIG_CHECK(logs.count(s.log_token) != 0, table("scene").string(), "[" + std::to_string(s.index) + "].log_token",
                 "unknown log token '", s.log_token, "'");
    }
  } else {
    TRIG_CHECK(trimmed, table("log").string(), "", "table not found");
  }

  // Assemble the scenes.
  const std::string scene_file = table("scene").string(), sample_file = table("sample").string(),
                    data_file = table("sample_data").string(), pose_file = table("ego_pose").string();
  const auto& cameras = nuscenes_camera_names();
  std::vector<std::shared_ptr<NuScenesScene>> out;
  for (const auto& rec : scene_records) {
    if (chosen_tokens.count(rec.token) == 0) continue;
    const std::string scene_field = "[" + std::to_string(rec.index) + "]";
    // The keyframe chain.
    std::vector<const Sample*> chain;
    if (rec.has_first) {
      std::string token = rec.first_sample_token;
      std::string from = scene_field + ".first_sample_token";
      std::string from_file = scene_file;
      TRIG_CHECK(!token.empty(), scene_file, from, "is empty (scene ", rec.name, " has no samples)");
      while (!token.empty()) {
        const auto it = samples.find(token);
        TRIG_CHECK(it != samples.end(), from_file, from, "unknown sample token '", token, "' (scene ", rec.name, ")");
        const Sample& s = it->second;
        TRIG_CHECK(s.scene_token == rec.token, sample_file, "[" + std::to_string(s.index) + "].scene_token",
                   "sample ", s.token, " is reached from scene ", rec.name, " but names another scene");
        TRIG_CHECK(chain.size() < samples.size(), sample_file, "[" + std::to_string(s.index) + "].next",
                   "the next chain of scene ", rec.name, " loops");
        chain.push_back(&s);
        TRIG_CHECK(s.has_next, sample_file, "[" + std::to_string(s.index) + "].next", "required key is missing");
        token = s.next;
        from = "[" + std::to_string(s.index) + "].next";
        from_file = sample_file;
      }
      if (!trimmed) {
        TRIG_CHECK(rec.nbr_samples == static_cast<int64_t>(chain.size()), scene_file, scene_field + ".nbr_samples",
                   "says ", rec.nbr_samples, " but the keyframe chain of ", rec.name, " has ", chain.size(), " samples");
      }
    } else {
      for (const auto& token : samples_of_scene[rec.token]) chain.push_back(&samples.at(token));
      std::sort(chain.begin(), chain.end(), [](const Sample* a, const Sample* b) { return a->timestamp < b->timestamp; });
      TRIG_CHECK(!chain.empty(), scene_file, scene_field, "scene ", rec.name, " has no samples");
    }

    auto scene = std::shared_ptr<NuScenesScene>(new NuScenesScene());
    scene->info_.dataset = "nuscenes";
    scene->info_.scene = rec.name;
    std::vector<std::string> calib_tokens(cameras.size());
    for (size_t t = 0; t < chain.size(); ++t) {
      const Sample& s = *chain[t];
      const std::string sample_field = "[" + std::to_string(s.index) + "]";
      std::map<std::string, const SampleData*> by_channel;
      for (const auto& d : data_of_sample[s.token]) {
        const auto [it, fresh] = by_channel.emplace(d.channel, &d);
        TRIG_CHECK(fresh, data_file, "[" + std::to_string(d.index) + "]", "a second keyframe of ", d.channel,
                   " for sample ", s.token, " (first: [", it->second->index, "])");
      }
      const auto view_of = [&](const std::string& channel) -> const SampleData& {
        const auto it = by_channel.find(channel);
        TRIG_CHECK(it != by_channel.end(), data_file, "sample_token", "sample ", s.token, " (scene ", rec.name,
                   ") has no keyframe sample_data for ", channel);
        return *it->second;
      };
      const auto pose_of = [&](const SampleData& d) -> const Eigen::Matrix4d& {
        const auto it = poses.find(d.ego_pose_token);
        TRIG_CHECK(it != poses.end(), data_file, "[" + std::to_string(d.index) + "].ego_pose_token", "ego pose '",
                   d.ego_pose_token, "' not found in ", pose_file);
        return it->second.world_from_ego;
      };
      const auto check_file = [&](const SampleData& d) {
        const fs::path p = root / d.filename;
        TRIG_CHECK(!check_files || fs::is_regular_file(p, ec), data_file, "[" + std::to_string(d.index) + "].filename",
                   "file not found: ", p.string());
        return p;
      };
      const SampleData& lidar = view_of(kLidar);
      const CalibratedSensor& lidar_calib = calibrated.at(lidar.calibrated_sensor_token);
      const Eigen::Matrix4d world_from_lidar = pose_of(lidar) * lidar_calib.ego_from_sensor;

      NuScenesScene::Frame frame;
      frame.sample_token = s.token;
      frame.lidar = check_file(lidar);
      FrameInfo info;
      for (size_t c = 0; c < cameras.size(); ++c) {
        const SampleData& d = view_of(cameras[c]);
        const CalibratedSensor& calib = calibrated.at(d.calibrated_sensor_token);
        const std::string where = "[" + std::to_string(calib.index) + "]";
        if (t == 0) {
          CameraInfo cam;
          cam.name = cameras[c];
          cam.width = d.width;
          cam.height = d.height;
          cam.K = calib.K;
          cam.ego_from_cam = calib.ego_from_sensor;
          scene->info_.cameras.push_back(cam);
          calib_tokens[c] = d.calibrated_sensor_token;
        } else if (d.calibrated_sensor_token != calib_tokens[c]) {
          const auto& cam = scene->info_.cameras[c];
          TRIG_CHECK((calib.K - cam.K).cwiseAbs().maxCoeff() < 1e-9 &&
                         (calib.ego_from_sensor - cam.ego_from_cam).cwiseAbs().maxCoeff() < 1e-9,
                     table("calibrated_sensor").string(), where, "the calibration of ", cameras[c],
                     " changes within scene ", rec.name, " (sample ", s.token, ")");
        }
        const auto& cam = scene->info_.cameras[c];
        TRIG_CHECK(d.width == cam.width && d.height == cam.height, data_file, "[" + std::to_string(d.index) + "].width",
                   "image size of ", cameras[c], " changes within scene ", rec.name, ": ", d.width, "x", d.height, " vs ",
                   cam.width, "x", cam.height);
        const Eigen::Matrix4d& world_from_ego = pose_of(d);
        NuScenesScene::CameraView view;
        view.image = check_file(d);
        view.sample_data_token = d.token;
        view.world_from_cam = world_from_ego * calib.ego_from_sensor;
        view.cam_from_lidar = geometry::invert_rigid(view.world_from_cam) * world_from_lidar;
        if (c == 0) {
          info.timestamp_us = d.timestamp;
          info.world_from_ego = world_from_ego;
        }
        info.images.push_back(view.image.string());
        info.depth.push_back(frame.lidar.string());
        info.world_from_cam.push_back(view.world_from_cam);  // its own exposure's ego pose
        frame.views.push_back(std::move(view));
      }
      if (!scene->info_.frames.empty()) {
        TRIG_CHECK(info.timestamp_us > scene->info_.frames.back().timestamp_us, sample_file, sample_field + ".timestamp",
                   "keyframes of scene ", rec.name, " are not in increasing time order");
      }
      scene->info_.frames.push_back(std::move(info));
      scene->frames_.push_back(std::move(frame));
    }
    out.push_back(std::move(scene));
  }
  TRIG_CHECK(!out.empty(), options.root, "split", "no nuScenes scenes selected");
  return out;
}

at::Tensor NuScenesScene::image(size_t frame, size_t camera) const {
  const auto& path = image_path(frame, camera);
  auto img = io::read_image_rgb(path);
  const auto& cam = info_.cameras[camera];
  TRIG_CHECK(img.size(1) == cam.height && img.size(2) == cam.width, path.string(), "", "image is ", img.size(2), "x",
             img.size(1), " but sample_data declares ", cam.width, "x", cam.height, " for ", cam.name);
  return img;
}

at::Tensor NuScenesScene::depth(size_t frame, size_t camera) const {
  const auto& cam = info_.cameras.at(camera);
  const auto points = read_nuscenes_lidar(lidar_path(frame));
  const auto in_cam = transform_points(cam_from_lidar(frame, camera), points.narrow(1, 0, 3));
  return depth_from_points(in_cam, cam.K, cam.width, cam.height);
}

at::Tensor NuScenesScene::image_on_grid(size_t frame, size_t camera, int64_t width, int64_t height, bool reduced) const {
  const auto& cam = info_.cameras.at(camera);
  return io::read_image_rgb_resized(image_path(frame, camera), cam.width, cam.height, width, height, reduced);
}

at::Tensor NuScenesScene::depth_on_grid(size_t frame, size_t camera, int64_t width, int64_t height) const {
  const auto& cam = info_.cameras.at(camera);
  const auto points = read_nuscenes_lidar(lidar_path(frame));
  return depth_from_points(points, cam_from_lidar(frame, camera), cam.K, cam.width, cam.height, width, height);
}

const Eigen::Matrix4d& NuScenesScene::world_from_cam(size_t frame, size_t camera) const {
  return frames_.at(frame).views.at(camera).world_from_cam;
}

Eigen::Matrix4d NuScenesScene::ego_from_cam_at(size_t frame, size_t camera) const {
  return geometry::invert_rigid(info_.frames.at(frame).world_from_ego) * world_from_cam(frame, camera);
}

const Eigen::Matrix4d& NuScenesScene::cam_from_lidar(size_t frame, size_t camera) const {
  return frames_.at(frame).views.at(camera).cam_from_lidar;
}

const fs::path& NuScenesScene::lidar_path(size_t frame) const { return frames_.at(frame).lidar; }

const fs::path& NuScenesScene::image_path(size_t frame, size_t camera) const {
  return frames_.at(frame).views.at(camera).image;
}

const std::string& NuScenesScene::sample_token(size_t frame) const { return frames_.at(frame).sample_token; }

const std::string& NuScenesScene::sample_data_token(size_t frame, size_t camera) const {
  return frames_.at(frame).views.at(camera).sample_data_token;
}

void register_nuscenes_reader() {
  register_reader("nuscenes", [](const ReaderOptions& o) {
    const auto scenes = open_nuscenes(o);
    return std::vector<ScenePtr>(scenes.begin(), scenes.end());
  });
}

}  // namespace trig::data
