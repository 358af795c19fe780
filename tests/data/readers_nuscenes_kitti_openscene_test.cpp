// Native readers: nuScenes v1.0, KITTI raw + depth, OpenScene.
// Suites named Data* read the real samples in ../shared/fixtures (label `data`) and skip when it is
// absent; the others run on small files written here.
#include <gtest/gtest.h>

#include <ATen/Parallel.h>
#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>

#include "tests/support/model_view_check.h"
#include "tests/support/shared_data.h"
#include "trig/data/datasets/kitti.h"
#include "trig/data/datasets/nuscenes.h"
#include "trig/data/datasets/reader_support.h"
#include "trig/data/datasets/openscene.h"
#include "trig/data/lidar.h"
#include "trig/data/sampler.h"
#include "trig/data/transforms.h"
#include "trig/geometry/transform.h"
#include "trig/io/file.h"
#include "trig/io/image.h"

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace trig::data {
namespace {

using test::expect_error;
using test::ScratchDir;
using test::write_bytes;

// ---- helpers ------------------------------------------------------------------------------------

// The rotation of a unit quaternion (w, x, y, z), written out as in reference/datasets.md §0 (an
// implementation independent of trig/geometry).
Eigen::Matrix3d rotation_wxyz(double w, double x, double y, double z) {
  Eigen::Matrix3d R;
  R << 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),  //
      2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),   //
      2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y);
  return R;
}

Eigen::Matrix4d pose_from_json(const json& rotation, const json& translation) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = rotation_wxyz(rotation[0], rotation[1], rotation[2], rotation[3]);
  T.topRightCorner<3, 1>() = Eigen::Vector3d(translation[0], translation[1], translation[2]);
  return T;
}

json read_json(const fs::path& p) { return json::parse(io::read_file(p)); }

const json& find_token(const json& table, const std::string& token) {
  for (const auto& r : table) {
    if (r["token"] == token) return r;
  }
  throw std::runtime_error("token not found: " + token);
}

double median_of_valid(const at::Tensor& depth) {
  const auto v = depth.masked_select(depth > 0);
  return v.numel() == 0 ? 0.0 : std::get<0>(v.sort()).index({v.numel() / 2}).item<double>();
}

ReaderOptions reader(const std::string& type, const fs::path& root, std::map<std::string, std::string> extra = {}) {
  ReaderOptions o;
  o.type = type;
  o.root = root.string();
  o.extra = std::move(extra);
  return o;
}

// ================================================================================================
// nuScenes
// ================================================================================================

constexpr const char* kNuScenesFixture = "fixtures/nuscenes/ros2_bevfusion_demo/data/nuscenes";

// A small, complete v1.0 dataset written from scratch: one log, `samples` keyframes of one scene,
// six 16x9 cameras + LIDAR_TOP, each sensor with its own ego pose (the ego moves along x at
// 10 m/s and the cameras fire 5 ms apart).
struct SyntheticNuScenes {
  fs::path root;
  json sensor = json::array(), calibrated_sensor = json::array(), ego_pose = json::array(),
       sample_data = json::array(), sample = json::array(), scene = json::array(), log = json::array();
  std::vector<std::vector<float>> lidar_points;  // x y z intensity ring, per sample

  SyntheticNuScenes(const fs::path& dir, int samples) : root(dir) {
    const std::vector<std::string> channels = {"CAM_FRONT",      "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK",
                                               "CAM_BACK_LEFT", "CAM_FRONT_LEFT",  "LIDAR_TOP"};
    const std::vector<double> yaw = {0, -55, -110, 180, 110, 55};
    log.push_back({{"token", "log0"}, {"logfile", "n000-synthetic"}, {"vehicle", "v"}, {"date_captured", "2018-01-01"},
                   {"location", "nowhere"}});
    for (size_t i = 0; i < channels.size(); ++i) {
      const bool cam = i < 6;
      sensor.push_back({{"token", "sensor" + std::to_string(i)}, {"channel", channels[i]}, {"modality", cam ? "camera" : "lidar"}});
      json rotation, intrinsic = json::array();
      if (cam) {
        // camera z (optical axis) -> ego direction at `yaw`; camera x -> ego right; camera y -> down.
        const double a = yaw[i] * M_PI / 180.0;
        Eigen::Matrix3d R;
        R.col(2) = Eigen::Vector3d(std::cos(a), std::sin(a), 0);
        R.col(1) = Eigen::Vector3d(0, 0, -1);
        R.col(0) = R.col(1).cross(R.col(2));
        const Eigen::Quaterniond q(R);
        rotation = {q.w(), q.x(), q.y(), q.z()};
        intrinsic = {{10.0 + i, 0.0, 8.0}, {0.0, 10.0 + i, 4.5}, {0.0, 0.0, 1.0}};
      } else {
        const double a = -M_PI / 4;  // -90 deg yaw, like LIDAR_TOP
        rotation = {std::cos(a), 0.0, 0.0, std::sin(a)};
      }
      calibrated_sensor.push_back({{"token", "calib" + std::to_string(i)},
                                   {"sensor_token", "sensor" + std::to_string(i)},
                                   {"translation", {1.0 + 0.1 * i, 0.05 * i, 1.5}},
                                   {"rotation", rotation},
                                   {"camera_intrinsic", intrinsic}});
    }
    for (int s = 0; s < samples; ++s) {
      const std::string st = "sample" + std::to_string(s);
      const int64_t t0 = 1000000 + s * 500000;
      sample.push_back({{"token", st},
                        {"timestamp", t0},
                        {"scene_token", "scene0"},
                        {"prev", s == 0 ? "" : "sample" + std::to_string(s - 1)},
                        {"next", s + 1 == samples ? "" : "sample" + std::to_string(s + 1)}});
      for (size_t i = 0; i < channels.size(); ++i) {
        const bool cam = i < 6;
        const int64_t t = t0 + (cam ? static_cast<int64_t>(i) * 5000 : 0);
        const std::string sd = "sd" + std::to_string(s) + "_" + std::to_string(i);
        const double x = 10.0 * (t - 1000000) * 1e-6;
        const double h = 0.01 * s;  // slow yaw
        ego_pose.push_back({{"token", "ep" + sd}, {"timestamp", t}, {"rotation", {std::cos(h), 0.0, 0.0, std::sin(h)}},
                            {"translation", {100.0 + x, 200.0, 0.0}}});
        const std::string file = std::string("samples/") + channels[i] + "/" + sd + (cam ? ".jpg" : ".pcd.bin");
        sample_data.push_back({{"token", sd},
                               {"sample_token", st},
                               {"ego_pose_token", "ep" + sd},
                               {"calibrated_sensor_token", "calib" + std::to_string(i)},
                               {"timestamp", t},
                               {"fileformat", cam ? "jpg" : "pcd"},
                               {"is_key_frame", true},
                               {"height", cam ? 9 : 0},
                               {"width", cam ? 16 : 0},
                               {"filename", file},
                               {"prev", ""},
                               {"next", ""}});
        // A non-keyframe sweep that the reader must ignore.
        json sweep = sample_data.back();
        sweep["token"] = sd + "_sweep";
        sweep["is_key_frame"] = false;
        sweep["filename"] = "sweeps/missing.jpg";
        sample_data.push_back(sweep);
      }
      // Points 5..20 m ahead of the LiDAR, spread around.
      std::vector<float> pts;
      for (int k = 0; k < 200; ++k) {
        const double a = k * 2 * M_PI / 200, r = 5 + (k % 16);
        pts.insert(pts.end(), {static_cast<float>(r * std::cos(a)), static_cast<float>(r * std::sin(a)), -1.0f,
                               static_cast<float>(k % 256), static_cast<float>(k % 32)});
      }
      lidar_points.push_back(pts);
    }
    scene.push_back({{"token", "scene0"},
                     {"log_token", "log0"},
                     {"nbr_samples", samples},
                     {"first_sample_token", "sample0"},
                     {"last_sample_token", "sample" + std::to_string(samples - 1)},
                     {"name", "scene-0001"},
                     {"description", "synthetic"}});
  }

  void write() const {
    const fs::path t = root / "v1.0-mini";
    fs::create_directories(t);
    write_bytes(t / "sensor.json", sensor.dump());
    write_bytes(t / "calibrated_sensor.json", calibrated_sensor.dump());
    write_bytes(t / "ego_pose.json", ego_pose.dump());
    write_bytes(t / "sample_data.json", sample_data.dump());
    write_bytes(t / "sample.json", sample.dump());
    write_bytes(t / "scene.json", scene.dump());
    write_bytes(t / "log.json", log.dump());
    size_t lidar_index = 0;
    for (const auto& sd : sample_data) {
      if (sd["is_key_frame"] != true) continue;
      const fs::path p = root / sd["filename"].get<std::string>();
      fs::create_directories(p.parent_path());
      if (sd["fileformat"] == "jpg") {
        io::write_image(p, at::full({3, 9, 16}, 0.5));
      } else {
        const auto& pts = lidar_points[lidar_index++];
        write_bytes(p, std::string(reinterpret_cast<const char*>(pts.data()), pts.size() * sizeof(float)));
      }
    }
  }
  std::vector<std::shared_ptr<NuScenesScene>> open(std::map<std::string, std::string> extra = {}) const {
    return open_nuscenes(reader("nuscenes", root, std::move(extra)));
  }
};

Eigen::Matrix4d synthetic_pose(const json& table, const std::string& token) {
  const json& r = find_token(table, token);
  return pose_from_json(r["rotation"], r["translation"]);
}

TEST(NuScenesReader, WalksTheKeyframeChainInDvgtCameraOrder) {
  ScratchDir dir;
  SyntheticNuScenes ds(dir.path(), 3);
  ds.write();
  const auto scenes = ds.open();
  ASSERT_EQ(scenes.size(), 1u);
  const auto& info = scenes[0]->info();
  EXPECT_EQ(info.dataset, "nuscenes");
  EXPECT_EQ(info.scene, "scene-0001");
  ASSERT_EQ(info.cameras.size(), 6u);
  EXPECT_EQ(info.cameras[0].name, "CAM_FRONT");
  EXPECT_EQ(info.cameras[1].name, "CAM_FRONT_RIGHT");
  EXPECT_EQ(info.cameras[2].name, "CAM_FRONT_LEFT");
  EXPECT_EQ(info.cameras[3].name, "CAM_BACK");
  EXPECT_EQ(info.cameras[4].name, "CAM_BACK_RIGHT");
  EXPECT_EQ(info.cameras[5].name, "CAM_BACK_LEFT");
  ASSERT_EQ(info.frames.size(), 3u);
  // CAM_FRONT_LEFT is the 6th channel of the tables (calib5, fx = 15).
  EXPECT_DOUBLE_EQ(info.cameras[2].K(0, 0), 15.0);
  EXPECT_DOUBLE_EQ(info.cameras[2].K(0, 2), 8.0);
  EXPECT_EQ(info.cameras[2].width, 16);
  EXPECT_EQ(info.cameras[2].height, 9);
  const auto& calib = find_token(ds.calibrated_sensor, "calib5");
  EXPECT_LT((info.cameras[2].ego_from_cam - pose_from_json(calib["rotation"], calib["translation"])).cwiseAbs().maxCoeff(),
            1e-12);
  for (size_t t = 0; t < 3; ++t) {
    const std::string sd_front = "sd" + std::to_string(t) + "_0";
    EXPECT_EQ(info.frames[t].timestamp_us, 1000000 + static_cast<int64_t>(t) * 500000);
    EXPECT_LT((info.frames[t].world_from_ego - synthetic_pose(ds.ego_pose, "ep" + sd_front)).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_EQ(scenes[0]->sample_token(t), "sample" + std::to_string(t));
    EXPECT_EQ(scenes[0]->sample_data_token(t, 2), "sd" + std::to_string(t) + "_5");
    ASSERT_EQ(info.frames[t].images.size(), 6u);
    EXPECT_EQ(fs::path(info.frames[t].images[2]).filename(), "sd" + std::to_string(t) + "_5.jpg");
  }
  // The exact per-view pose uses the camera's own ego pose (5 ms x 5 later = 0.25 m further).
  const Eigen::Matrix4d exact = synthetic_pose(ds.ego_pose, "epsd1_5") * pose_from_json(calib["rotation"], calib["translation"]);
  EXPECT_LT((scenes[0]->world_from_cam(1, 2) - exact).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((info.frames[1].world_from_ego * scenes[0]->ego_from_cam_at(1, 2) - exact).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_NEAR((scenes[0]->ego_from_cam_at(1, 2).topRightCorner<3, 1>() - info.cameras[2].ego_from_cam.topRightCorner<3, 1>())
                  .norm(),
              0.25, 1e-6);
  const auto img = scenes[0]->image(2, 5);
  EXPECT_EQ(img.sizes(), (at::IntArrayRef{3, 9, 16}));
}

TEST(NuScenesReader, DepthUsesTheExactLidarToCameraChain) {
  ScratchDir dir;
  SyntheticNuScenes ds(dir.path(), 2);
  ds.write();
  const auto scene = ds.open().at(0);
  for (size_t c = 0; c < 6; ++c) {
    const std::string cam_sd = "sd1_" + std::to_string(c == 0 ? 0 : c == 1 ? 1 : c == 2 ? 5 : c == 3 ? 3 : c == 4 ? 2 : 4);
    const json& sd = find_token(ds.sample_data, cam_sd);
    const Eigen::Matrix4d ego_from_cam = synthetic_pose(ds.calibrated_sensor, sd["calibrated_sensor_token"]);
    const Eigen::Matrix4d ego_from_lidar = synthetic_pose(ds.calibrated_sensor, "calib6");
    const Eigen::Matrix4d cam_from_lidar = ego_from_cam.inverse() * synthetic_pose(ds.ego_pose, "ep" + cam_sd).inverse() *
                                           synthetic_pose(ds.ego_pose, "epsd1_6") * ego_from_lidar;
    EXPECT_LT((scene->cam_from_lidar(1, c) - cam_from_lidar).cwiseAbs().maxCoeff(), 1e-9) << c;
    // Project by hand: nearest point per rounded pixel, z in (1,150).
    const auto& cam = scene->info().cameras[c];
    at::Tensor expected = at::zeros({cam.height, cam.width});
    const auto& pts = ds.lidar_points[1];
    for (size_t k = 0; k < pts.size(); k += 5) {
      const Eigen::Vector4d p = cam_from_lidar * Eigen::Vector4d(pts[k], pts[k + 1], pts[k + 2], 1);
      if (!(p.z() > 1 && p.z() < 150)) continue;
      const double u = std::round(cam.K(0, 0) * p.x() / p.z() + cam.K(0, 2)), v = std::round(cam.K(1, 1) * p.y() / p.z() + cam.K(1, 2));
      if (u < 0 || v < 0 || u >= cam.width || v >= cam.height) continue;
      auto cell = expected.index({static_cast<int64_t>(v), static_cast<int64_t>(u)});
      const float z = static_cast<float>(p.z());
      if (cell.item<float>() == 0 || z < cell.item<float>()) cell.fill_(z);
    }
    const auto depth = scene->depth(1, c);
    ASSERT_EQ(depth.sizes(), expected.sizes());
    EXPECT_GT(expected.gt(0).sum().item<int64_t>(), 0) << c;
    EXPECT_TRUE(at::allclose(depth, expected, 1e-5, 1e-5)) << c;
  }
}

TEST(NuScenesReader, SplitListsScenesAndOptions) {
  ScratchDir dir;
  SyntheticNuScenes ds(dir.path(), 2);
  ds.write();
  write_bytes(dir / "val.txt", "# comment\nscene-0001\n");
  auto o = reader("nuscenes", dir.path());
  o.split = (dir / "val.txt").string();
  EXPECT_EQ(open_nuscenes(o).size(), 1u);
  write_bytes(dir / "other.txt", "scene-0002\n");
  o.split = (dir / "other.txt").string();
  expect_error([&] { open_nuscenes(o); }, dir.path().string(), "scene-0002");
  o.extra["on_missing"] = "skip";
  expect_error([&] { open_nuscenes(o); }, dir.path().string(), "no nuScenes scenes selected");
  o.split.clear();
  o.extra = {{"exclude", (dir / "val.txt").string()}};
  expect_error([&] { open_nuscenes(o); }, dir.path().string(), "no nuScenes scenes selected");
  o.extra = {{"exclude", (dir / "other.txt").string() + "," + (dir / "val.txt").string()}};
  expect_error([&] { open_nuscenes(o); }, dir.path().string(), "no nuScenes scenes selected");
  o.extra = {{"exclude", (dir / "other.txt").string()}};
  EXPECT_EQ(open_nuscenes(o).size(), 1u);
  o.extra = {{"exclude", (dir / "missing.txt").string()}};
  expect_error([&] { open_nuscenes(o); }, (dir / "missing.txt").string(), "scene-list file not found");
  expect_error([&] { ds.open({{"verison", "v1.0-mini"}}); }, dir.path().string(), "did you mean 'version'");
  expect_error([&] { ds.open({{"version", "v1.0-trainval"}}); }, (dir / "v1.0-trainval").string(), "not found");
  write_bytes(dir / "dup.txt", "scene-0001\nscene-0001\n");
  o.extra.clear();
  o.split = (dir / "dup.txt").string();
  expect_error([&] { open_nuscenes(o); }, (dir / "dup.txt").string(), "duplicate");
  // Through the registry.
  register_nuscenes_reader();
  EXPECT_EQ(open_scenes(reader("nuscenes", dir.path())).size(), 1u);
}

TEST(NuScenesReader, BadTablesAreErrorsNamingFileAndField) {
  ScratchDir dir;
  const fs::path tables = dir / "v1.0-mini";
  struct Case {
    const char* what;
    std::function<void(SyntheticNuScenes&)> edit;
    const char* file;
    const char* word;
  };
  const std::vector<Case> cases = {
      {"missing key", [](SyntheticNuScenes& d) { d.calibrated_sensor[2].erase("translation"); }, "calibrated_sensor.json",
       "[2].translation: required key is missing"},
      {"wrong type", [](SyntheticNuScenes& d) { d.sample_data[0]["timestamp"] = "soon"; }, "sample_data.json",
       "[0].timestamp: expected an integer, got a string"},
      {"short list", [](SyntheticNuScenes& d) { d.ego_pose[1]["rotation"] = {1.0, 0.0, 0.0}; }, "ego_pose.json",
       "expected a list of 4 numbers"},
      {"non-unit quaternion", [](SyntheticNuScenes& d) { d.ego_pose[0]["rotation"] = {2.0, 0.0, 0.0, 0.0}; },
       "ego_pose.json", "unit quaternion"},
      {"bad intrinsic", [](SyntheticNuScenes& d) { d.calibrated_sensor[0]["camera_intrinsic"][2] = {0.0, 1.0, 1.0}; },
       "calibrated_sensor.json", "pinhole"},
      {"unknown token", [](SyntheticNuScenes& d) { d.sample_data[0]["calibrated_sensor_token"] = "nope"; },
       "sample_data.json", "unknown calibrated_sensor token 'nope'"},
      {"no first sample", [](SyntheticNuScenes& d) { d.scene[0].erase("first_sample_token"); }, "scene.json",
       "first_sample_token: required key is missing"},
      {"broken chain", [](SyntheticNuScenes& d) { d.sample[0]["next"] = "sample9"; }, "sample.json",
       "unknown sample token 'sample9'"},
      {"loop", [](SyntheticNuScenes& d) { d.sample[1]["next"] = "sample0"; }, "sample.json", "loops"},
      {"nbr_samples", [](SyntheticNuScenes& d) { d.scene[0]["nbr_samples"] = 5; }, "scene.json", "nbr_samples"},
      {"missing keyframe", [](SyntheticNuScenes& d) { d.sample_data[6]["is_key_frame"] = false; }, "sample_data.json",
       "has no keyframe sample_data for CAM_BACK"},
      {"is_key_frame type", [](SyntheticNuScenes& d) { d.sample_data[3]["is_key_frame"] = 1; }, "sample_data.json",
       "[3].is_key_frame: expected a boolean"},
      {"unknown log", [](SyntheticNuScenes& d) { d.scene[0]["log_token"] = "log9"; }, "scene.json", "unknown log token"},
      {"duplicate keyframe", [](SyntheticNuScenes& d) { d.sample_data[1]["is_key_frame"] = true; }, "sample_data.json",
       "a second keyframe of CAM_FRONT"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.what);
    fs::remove_all(dir.path());
    fs::create_directories(dir.path());
    SyntheticNuScenes ds(dir.path(), 2);
    c.edit(ds);
    ds.write();
    expect_error([&] { ds.open(); }, (tables / c.file).string(), c.word);
  }
  // Syntax errors and non-list tables.
  SyntheticNuScenes ds(dir.path(), 2);
  ds.write();
  const std::string good = test::read_bytes(tables / "sample.json");
  write_bytes(tables / "sample.json", good.substr(0, good.size() / 2));
  expect_error([&] { ds.open(); }, (tables / "sample.json").string(), "not valid JSON");
  write_bytes(tables / "sample.json", "{\"token\": 1}");
  expect_error([&] { ds.open(); }, (tables / "sample.json").string(), "expected a JSON list of records");
  write_bytes(tables / "sample.json", "[1, 2]");
  expect_error([&] { ds.open(); }, (tables / "sample.json").string(), "[0]: expected an object");
  write_bytes(tables / "sample.json", good);
  fs::remove(tables / "ego_pose.json");
  expect_error([&] { ds.open(); }, (tables / "ego_pose.json").string(), "table not found");
  ds.write();
  // Missing and truncated data files.
  const fs::path image = dir / "samples/CAM_BACK/sd1_3.jpg";
  fs::remove(image);
  expect_error([&] { ds.open(); }, image.string(), "file not found");
  const auto scene = ds.open({{"check_files", "false"}}).at(0);
  expect_error([&] { scene->image(1, 3); }, image.string(), "");
  const fs::path lidar = dir / "samples/LIDAR_TOP/sd1_6.pcd.bin";
  const std::string bytes = test::read_bytes(lidar);
  write_bytes(lidar, bytes.substr(0, bytes.size() - 7));
  expect_error([&] { scene->depth(1, 0); }, lidar.string(), "not a multiple of 20");
  write_bytes(lidar, "");
  expect_error([&] { scene->depth(1, 0); }, lidar.string(), "empty");
  // An image whose size differs from sample_data's.
  io::write_image(image, at::zeros({3, 10, 16}));
  expect_error([&] { scene->image(1, 3); }, image.string(), "declares 16x9");
}

TEST(NuScenesReader, SplitListsOfTheRepository) {
  using reader_support::read_scene_list;
  const fs::path dir = test::source_dir() / "datasets";
  const auto val = read_scene_list(dir / "nuscenes/splits/val.txt");
  EXPECT_EQ(val.size(), 150u);  // the devkit's splits.val
  EXPECT_EQ(val.front(), "scene-0003");
  EXPECT_EQ(val.back(), "scene-1073");
  const auto mini_val = read_scene_list(dir / "nuscenes/splits/mini_val.txt");
  EXPECT_EQ(mini_val, (std::vector<std::string>{"scene-0103", "scene-0916"}));
  for (const auto& name : mini_val) EXPECT_NE(std::find(val.begin(), val.end(), name), val.end());
  EXPECT_EQ(read_scene_list(dir / "nuscenes/splits/mini_train.txt").size(), 8u);
  const auto kitti_val = read_scene_list(dir / "kitti/splits/val.txt");
  EXPECT_EQ(kitti_val.size(), 13u);
  // DVGT's missing comma joined these two; here they are separate entries.
  const auto excluded = read_scene_list(dir / "kitti/splits/excluded.txt");
  EXPECT_EQ(excluded.size(), 5u);
  EXPECT_NE(std::find(excluded.begin(), excluded.end(), "2011_09_29_drive_0108_sync"), excluded.end());
  EXPECT_NE(std::find(excluded.begin(), excluded.end(), "2011_09_26_drive_0093_sync"), excluded.end());
  for (const auto& name : excluded) EXPECT_EQ(std::find(kitti_val.begin(), kitti_val.end(), name), kitti_val.end());
}

TEST(DataNuScenes, FixtureSceneHasTheTablesCalibration) {
  TRIG_REQUIRE_SHARED(root, kNuScenesFixture);
  expect_error([&] { open_nuscenes(reader("nuscenes", root)); }, (root / "v1.0-test/scene.json").string(),
               "first_sample_token: required key is missing");
  const auto scenes = open_nuscenes(reader("nuscenes", root, {{"allow_trimmed_tables", "true"}}));
  ASSERT_EQ(scenes.size(), 1u);
  const auto& scene = *scenes[0];
  const auto& info = scene.info();
  EXPECT_EQ(info.scene, "scene-0061");
  ASSERT_EQ(info.frames.size(), 1u);
  ASSERT_EQ(info.cameras.size(), 6u);
  EXPECT_EQ(scene.sample_token(0), "ca9a282c9e77460f8360f564131a8af5");
  const json calibrated = read_json(root / "v1.0-test/calibrated_sensor.json");
  const json sample_data = read_json(root / "v1.0-test/sample_data.json");
  const json ego_pose = read_json(root / "v1.0-test/ego_pose.json");
  // CAM_FRONT, the values of reference/datasets.md §1.3.
  const auto& front = info.cameras[0];
  EXPECT_EQ(front.name, "CAM_FRONT");
  EXPECT_EQ(front.width, 1600);
  EXPECT_EQ(front.height, 900);
  EXPECT_DOUBLE_EQ(front.K(0, 0), 1266.417203046554);
  EXPECT_DOUBLE_EQ(front.K(1, 1), 1266.417203046554);
  EXPECT_DOUBLE_EQ(front.K(0, 2), 816.2670197447984);
  EXPECT_DOUBLE_EQ(front.K(1, 2), 491.50706579294757);
  EXPECT_EQ(info.frames[0].timestamp_us, 1532402927612460);
  // Camera +z maps to ego +x (forward).
  EXPECT_GT(front.ego_from_cam(0, 2), 0.99);
  for (size_t c = 0; c < 6; ++c) {
    const json& sd = find_token(sample_data, scene.sample_data_token(0, c));
    const json& cs = find_token(calibrated, sd["calibrated_sensor_token"]);
    const auto& cam = info.cameras[c];
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) EXPECT_DOUBLE_EQ(cam.K(i, j), cs["camera_intrinsic"][i][j].get<double>());
    EXPECT_LT((cam.ego_from_cam - pose_from_json(cs["rotation"], cs["translation"])).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_NE(sd["filename"].get<std::string>().find(cam.name + "__"), std::string::npos);
    const json& ep = find_token(ego_pose, sd["ego_pose_token"]);
    EXPECT_LT((scene.world_from_cam(0, c) - pose_from_json(ep["rotation"], ep["translation"]) * cam.ego_from_cam)
                  .cwiseAbs()
                  .maxCoeff(),
              1e-9);
    if (c == 0) {
      EXPECT_LT((info.frames[0].world_from_ego - pose_from_json(ep["rotation"], ep["translation"])).cwiseAbs().maxCoeff(),
                1e-12);
    }
  }
  // The six exposures are ~43 ms apart: per-view overrides differ from the static rig by < 0.5 m.
  for (size_t c = 1; c < 6; ++c) {
    const double d = (scene.ego_from_cam_at(0, c) - info.cameras[c].ego_from_cam).topRightCorner<3, 1>().norm();
    EXPECT_GT(d, 0.01) << c;
    EXPECT_LT(d, 0.5) << c;
  }
  // The single source of a view's pose (data::world_from_cam) is each camera's own table pose, and a
  // clip carries it: the prior and the targets (cam_from_ref) see each camera where it was exposed.
  ClipRef ref;
  ref.frames = {0};
  for (int64_t c = 0; c < 6; ++c) ref.cameras.push_back(c);
  ResizeOptions resize;
  resize.width = 56;
  resize.height = 28;
  const auto clip = load_clip(scene, ref, resize);
  const auto rel = cam_from_ref(clip);
  for (size_t c = 0; c < 6; ++c) {
    const json& sd = find_token(sample_data, scene.sample_data_token(0, c));
    const json& ep = find_token(ego_pose, sd["ego_pose_token"]);
    const json& cs = find_token(calibrated, sd["calibrated_sensor_token"]);
    const Eigen::Matrix4d table = pose_from_json(ep["rotation"], ep["translation"]) * pose_from_json(cs["rotation"], cs["translation"]);
    EXPECT_LT((world_from_cam(info, 0, c) - table).cwiseAbs().maxCoeff(), 1e-9) << c;
    EXPECT_LT((geometry::to_matrix4d(clip.world_from_cam[0][c]) - table).cwiseAbs().maxCoeff(), 1e-9) << c;
    const double moved = (world_from_cam(info, 0, c) - info.frames[0].world_from_ego * info.cameras[c].ego_from_cam)
                             .topRightCorner<3, 1>()
                             .norm();
    if (c > 0) EXPECT_GT(moved, 0.01) << c;
    const json& sd0 = find_token(sample_data, scene.sample_data_token(0, 0));
    const json& ep0 = find_token(ego_pose, sd0["ego_pose_token"]);
    const json& cs0 = find_token(calibrated, sd0["calibrated_sensor_token"]);
    const Eigen::Matrix4d front = pose_from_json(ep0["rotation"], ep0["translation"]) * pose_from_json(cs0["rotation"], cs0["translation"]);
    EXPECT_LT((geometry::to_matrix4d(rel[0][c]) - table.inverse() * front).cwiseAbs().maxCoeff(), 1e-6) << c;
  }
}

TEST(DataNuScenes, LidarChainEqualsHandComposedMatrices) {
  TRIG_REQUIRE_SHARED(root, kNuScenesFixture);
  const auto scene = open_nuscenes(reader("nuscenes", root, {{"allow_trimmed_tables", "true"}})).at(0);
  const json calibrated = read_json(root / "v1.0-test/calibrated_sensor.json");
  const json sample_data = read_json(root / "v1.0-test/sample_data.json");
  const json ego_pose = read_json(root / "v1.0-test/ego_pose.json");
  const json* lidar = nullptr;
  for (const auto& sd : sample_data) {
    if (sd["filename"].get<std::string>().find("LIDAR_TOP") != std::string::npos) lidar = &sd;
  }
  ASSERT_NE(lidar, nullptr);
  const json& lcs = find_token(calibrated, (*lidar)["calibrated_sensor_token"]);
  const json& lep = find_token(ego_pose, (*lidar)["ego_pose_token"]);
  const Eigen::Matrix4d world_from_lidar = pose_from_json(lep["rotation"], lep["translation"]) *
                                           pose_from_json(lcs["rotation"], lcs["translation"]);
  const Eigen::Vector4d point(12.5, -3.25, 0.75, 1.0);  // a point in the LIDAR_TOP frame
  for (size_t c = 0; c < 6; ++c) {
    const json& sd = find_token(sample_data, scene->sample_data_token(0, c));
    const json& cs = find_token(calibrated, sd["calibrated_sensor_token"]);
    const json& ep = find_token(ego_pose, sd["ego_pose_token"]);
    const Eigen::Matrix4d cam_from_lidar = pose_from_json(cs["rotation"], cs["translation"]).inverse() *
                                           pose_from_json(ep["rotation"], ep["translation"]).inverse() * world_from_lidar;
    EXPECT_LT((scene->cam_from_lidar(0, c) * point - cam_from_lidar * point).norm(), 1e-9) << c;
  }
  EXPECT_EQ(scene->lidar_path(0), root / (*lidar)["filename"].get<std::string>());
}

TEST(DataNuScenes, LidarProjectsIntoEveryCamera) {
  TRIG_REQUIRE_SHARED(root, kNuScenesFixture);
  const auto scene = open_nuscenes(reader("nuscenes", root, {{"allow_trimmed_tables", "true"}})).at(0);
  const auto points = read_nuscenes_lidar(scene->lidar_path(0));
  EXPECT_EQ(points.size(0), 34688);  // 693 760 bytes / 20 (reference/datasets.md §1.4)
  EXPECT_GE(points.select(1, 3).min().item<float>(), 0.f);
  EXPECT_LE(points.select(1, 3).max().item<float>(), 255.f);
  EXPECT_LE(points.select(1, 4).max().item<float>(), 31.f);
  for (size_t c = 0; c < 6; ++c) {
    const auto depth = scene->depth(0, c);
    ASSERT_EQ(depth.sizes(), (at::IntArrayRef{900, 1600}));
    const auto valid = depth.gt(0);
    const int64_t n = valid.sum().item<int64_t>();
    EXPECT_GT(n, 1000) << c;
    EXPECT_LT(n, 10000) << c;
    EXPECT_GT(depth.masked_select(valid).min().item<float>(), 1.f);
    EXPECT_LT(depth.max().item<float>(), 150.f);
    if (c == 0) {
      // datasets.md §1.5: 3 067 points land in CAM_FRONT, median depth 10.4 m (several points may
      // share a pixel, so the pixel count is a little lower).
      EXPECT_GT(n, 2900);
      EXPECT_LE(n, 3067);
      EXPECT_NEAR(median_of_valid(depth), 10.4, 0.3);
    }
  }
}

TEST(DataNuScenes, ImagesDecodeAtTheDeclaredSize) {
  TRIG_REQUIRE_SHARED(root, kNuScenesFixture);
  const auto scene = open_nuscenes(reader("nuscenes", root, {{"allow_trimmed_tables", "true"}})).at(0);
  for (size_t c = 0; c < 6; ++c) {
    const auto img = scene->image(0, c);
    EXPECT_EQ(img.sizes(), (at::IntArrayRef{3, 900, 1600}));
    EXPECT_GT(img.std().item<float>(), 0.05f);
  }
}

TEST(DataNuScenes, TruncatedMmdetSweepsHaveWholePoints) {
  TRIG_REQUIRE_SHARED(dir, "fixtures/nuscenes/mmdetection3d/tests/data/nuscenes");
  const auto p = read_nuscenes_lidar(dir / "samples/LIDAR_TOP/n015-2018-08-02-17-16-37+0800__LIDAR_TOP__1533201470948018.pcd.bin");
  EXPECT_EQ(p.size(1), 5);
  EXPECT_GT(p.size(0), 0);
  EXPECT_LE(p.select(1, 4).max().item<float>(), 31.f);
  EXPECT_TRUE(p.isfinite().all().item<bool>());
}


// ================================================================================================
// KITTI
// ================================================================================================

constexpr const char* kKittiRaw = "fixtures/kitti/kitti_iterator/kitti_raw_mini";
constexpr const char* kKittiDepth = "fixtures/kitti/kitti_iterator/kitti_depth_mini";
constexpr const char* kKittiDrive = "2011_09_26_drive_0001_sync";

std::string frame_name(int64_t n, const char* ext) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%010lld.%s", static_cast<long long>(n), ext);
  return buf;
}

// Numbers of one key of a calib file, parsed independently of the reader.
std::vector<double> calib_numbers(const fs::path& file, const std::string& key) {
  std::ifstream in(file);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(key + ":", 0) != 0) continue;
    std::istringstream ss(line.substr(key.size() + 1));
    std::vector<double> v;
    for (double x; ss >> x;) v.push_back(x);
    return v;
  }
  throw std::runtime_error("no key " + key);
}

// A 12-frame drive with 12x8 images, synthetic calibration and an OXTS track moving 1 m east per
// frame (yaw 0: east = IMU forward).
struct SyntheticKitti {
  fs::path root;
  std::string date = "2011_01_02", drive = "2011_01_02_drive_0007_sync";
  int frames = 12;
  std::string cam_to_cam =
      "calib_time: 09-Jan-2012 13:57:47\n"
      "corner_dist: 9.950000e-02\n"
      "S_rect_00: 1.200000e+01 8.000000e+00\n"
      "R_rect_00: 1 0 0 0 1 0 0 0 1\n"
      "P_rect_02: 10 0 6 0.5 0 10 4 0.02 0 0 1 0.001\n"
      "S_rect_02: 1.200000e+01 8.000000e+00\n"
      "P_rect_03: 10 0 6 -5 0 10 4 0 0 0 1 0\n"
      "S_rect_03: 12 8\n";
  std::string velo_to_cam = "calib_time: x\nR: 0 -1 0 0 0 -1 1 0 0\nT: 0 -0.08 -0.27\ndelta_f: 0 0\n";
  std::string imu_to_velo = "calib_time: x\nR: 1 0 0 0 1 0 0 0 1\nT: -0.8 0.3 -0.8\n";
  std::vector<std::vector<float>> scans;

  explicit SyntheticKitti(const fs::path& dir) : root(dir) {
    for (int f = 0; f < frames; ++f) {
      std::vector<float> pts;
      for (int k = 0; k < 60; ++k) {
        pts.insert(pts.end(), {static_cast<float>(4 + k % 20), static_cast<float>(0.3 * (k % 7) - 1.0),
                               static_cast<float>(-0.5 + 0.1 * (k % 5)), 0.5f});
      }
      scans.push_back(pts);
    }
  }
  static std::string oxts_line(int frame) {
    const double er = 6378137.0, lat = 49.0, scale = std::cos(lat * M_PI / 180.0);
    const double lon = 8.0 + frame * 180.0 / (scale * M_PI * er);
    char buf[512];
    std::snprintf(buf, sizeof(buf),
                  "%.12f %.12f 116.0 0 0 0 0 10 10 0 0 0 0 9.8 0 0 9.8 0 0 0 0 0 0 0.1 0.05 4 11 6 6 6", lat, lon);
    return buf;
  }
  fs::path drive_dir() const { return root / date / drive; }
  void write() const {
    const fs::path d = root / date;
    fs::create_directories(d);
    write_bytes(d / "calib_cam_to_cam.txt", cam_to_cam);
    write_bytes(d / "calib_velo_to_cam.txt", velo_to_cam);
    write_bytes(d / "calib_imu_to_velo.txt", imu_to_velo);
    std::string stamps;
    for (int f = 0; f < frames; ++f) {
      char buf[64];
      std::snprintf(buf, sizeof(buf), "2011-01-02 10:00:%02d.%09d\n", f / 10, (f % 10) * 100000000 + 1234);
      stamps += buf;
    }
    for (const char* cam : {"image_02", "image_03"}) {
      fs::create_directories(drive_dir() / cam / "data");
      write_bytes(drive_dir() / cam / "timestamps.txt", stamps);
      for (int f = 0; f < frames; ++f) io::write_image(drive_dir() / cam / "data" / frame_name(f, "png"), at::full({3, 8, 12}, 0.25));
    }
    fs::create_directories(drive_dir() / "oxts" / "data");
    fs::create_directories(drive_dir() / "velodyne_points" / "data");
    for (int f = 0; f < frames; ++f) {
      write_bytes(drive_dir() / "oxts" / "data" / frame_name(f, "txt"), oxts_line(f) + "\n");
      const auto& s = scans[f];
      write_bytes(drive_dir() / "velodyne_points" / "data" / frame_name(f, "bin"),
                  std::string(reinterpret_cast<const char*>(s.data()), s.size() * sizeof(float)));
    }
  }
};

TEST(KittiReader, CalibrationChainMatchesTheDevkitProjection) {
  ScratchDir dir;
  SyntheticKitti ds(dir.path());
  ds.write();
  const auto calib = read_kitti_calibration(dir / ds.date);
  EXPECT_DOUBLE_EQ(calib.K[0](0, 0), 10.0);
  EXPECT_DOUBLE_EQ(calib.K[0](0, 2), 6.0);
  EXPECT_EQ(calib.width[1], 12);
  EXPECT_EQ(calib.height[1], 8);
  Eigen::Matrix<double, 3, 4> P;
  P << 10, 0, 6, 0.5, 0, 10, 4, 0.02, 0, 0, 1, 0.001;
  Eigen::Matrix4d Tv;
  Tv << 0, -1, 0, 0, 0, 0, -1, -0.08, 1, 0, 0, -0.27, 0, 0, 0, 1;
  for (const Eigen::Vector4d& X : {Eigen::Vector4d(10, 1, -0.5, 1), Eigen::Vector4d(25, -3, 1, 1)}) {
    const Eigen::Vector3d x = P * Tv * X;  // the devkit: P_rect · R_rect_00 (= I) · T_velo_to_cam
    const Eigen::Vector4d c = calib.cam_from_velo[0] * X;
    EXPECT_NEAR(c.z(), x.z(), 1e-12);
    EXPECT_NEAR(calib.K[0](0, 0) * c.x() / c.z() + calib.K[0](0, 2), x.x() / x.z(), 1e-12);
    EXPECT_NEAR(calib.K[0](1, 1) * c.y() / c.z() + calib.K[0](1, 2), x.y() / x.z(), 1e-12);
  }
  // ego = IMU: cam_from_imu = cam_from_velo · velo_from_imu.
  Eigen::Matrix4d velo_from_imu = Eigen::Matrix4d::Identity();
  velo_from_imu.topRightCorner<3, 1>() = Eigen::Vector3d(-0.8, 0.3, -0.8);
  EXPECT_LT((calib.cam_from_imu[1] - calib.cam_from_velo[1] * velo_from_imu).cwiseAbs().maxCoeff(), 1e-12);
  // Camera N is rectified camera 0 moved by K⁻¹·P_rect_0N[:,3]: (0.0494, 0.0016, 0.001) for 02 and
  // (-0.5, 0, 0) for 03.
  const Eigen::Matrix4d cam3_from_cam2 = calib.cam_from_velo[1] * calib.cam_from_velo[0].inverse();
  EXPECT_LT((cam3_from_cam2.topRightCorner<3, 1>() - Eigen::Vector3d(-0.5494, -0.0016, -0.001)).norm(), 1e-12);
  EXPECT_LT((cam3_from_cam2.topLeftCorner<3, 3>() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(KittiReader, OxtsPosesFollowConvertOxtsToPose) {
  ScratchDir dir;
  SyntheticKitti ds(dir.path());
  ds.write();
  std::vector<OxtsPacket> packets;
  for (int f = 0; f < 4; ++f) packets.push_back(read_oxts_packet(ds.drive_dir() / "oxts/data" / frame_name(f, "txt")));
  const auto poses = oxts_poses(packets);
  ASSERT_EQ(poses.size(), 4u);
  EXPECT_LT((poses[0] - Eigen::Matrix4d::Identity()).cwiseAbs().maxCoeff(), 1e-12);
  for (int f = 1; f < 4; ++f) {
    EXPECT_NEAR(poses[f](0, 3), f, 1e-4);  // 1 m east per frame = IMU forward at yaw 0
    EXPECT_NEAR(poses[f](1, 3), 0, 1e-6);
    EXPECT_LT((poses[f].topLeftCorner<3, 3>() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-12);
  }
  // A heading of 0.5 rad: the same motion relative to frame 0 stays along frame 0's forward axis.
  OxtsPacket a = packets[0], b = packets[0];
  a.values[5] = b.values[5] = 0.5;
  const double scale = std::cos(a.lat() * M_PI / 180.0);
  const double d = 3.0;  // metres along the heading
  b.values[1] += d * std::cos(0.5) * 180.0 / (scale * M_PI * 6378137.0);
  // Inverse Mercator for the northward part: ty = scale·er·ln(tan((90 + lat)·π/360)).
  b.values[0] = 2 * std::atan(std::exp(std::log(std::tan((90.0 + a.lat()) * M_PI / 360.0)) + d * std::sin(0.5) / (scale * 6378137.0))) *
                    360.0 / (2 * M_PI) -
                90.0;
  const auto rel = oxts_poses({a, b});
  EXPECT_NEAR(rel[1](0, 3), d, 1e-4);
  EXPECT_NEAR(rel[1](1, 3), 0.0, 1e-4);
}

TEST(KittiReader, OpensDrivesWithSampledFramesAndVelodyneDepth) {
  ScratchDir dir;
  SyntheticKitti ds(dir.path());
  ds.write();
  // 12 frames, edges of 2, step 3 -> frames 2, 5, 8.
  const auto scenes = open_kitti(reader("kitti", dir.path(), {{"frame_step", "3"}, {"edge_frames", "2"}}));
  ASSERT_EQ(scenes.size(), 1u);
  const auto& s = *scenes[0];
  EXPECT_EQ(s.info().dataset, "kitti");
  EXPECT_EQ(s.info().scene, ds.drive);
  ASSERT_EQ(s.info().frames.size(), 3u);
  EXPECT_EQ(s.frame_number(1), 5);
  EXPECT_NEAR(s.info().frames[1].world_from_ego(0, 3), 5.0, 1e-4);
  EXPECT_EQ(s.info().frames[1].timestamp_us - s.info().frames[0].timestamp_us, 300000);
  ASSERT_EQ(s.info().cameras.size(), 2u);
  EXPECT_EQ(s.info().cameras[0].name, "image_02");
  EXPECT_EQ(s.info().cameras[1].name, "image_03");
  // Default sampling (5 / 5) of a 12-frame drive keeps frame 5 only.
  EXPECT_EQ(open_kitti(reader("kitti", dir.path())).at(0)->info().frames.size(), 1u);
  // ego_from_cam · cam_from_imu = I, and the world pose of a camera composes as documented.
  EXPECT_LT((s.info().cameras[0].ego_from_cam * s.calibration().cam_from_imu[0] - Eigen::Matrix4d::Identity())
                .cwiseAbs()
                .maxCoeff(),
            1e-12);
  for (size_t c = 0; c < 2; ++c) {
    EXPECT_FALSE(s.has_official_depth(1, c));
    const auto depth = s.depth(1, c);
    ASSERT_EQ(depth.sizes(), (at::IntArrayRef{8, 12}));
    // Hand projection of the scan with the devkit formula.
    const auto& calib = s.calibration();
    Eigen::Matrix4d R0 = Eigen::Matrix4d::Identity();
    at::Tensor expected = at::zeros({8, 12});
    const auto& pts = ds.scans[5];
    for (size_t k = 0; k < pts.size(); k += 4) {
      const Eigen::Vector3d x = calib.P_rect[c] * R0 * calib.cam0_from_velo * Eigen::Vector4d(pts[k], pts[k + 1], pts[k + 2], 1);
      if (!(x.z() > 1 && x.z() < 150)) continue;
      const double u = std::round(x.x() / x.z()), v = std::round(x.y() / x.z());
      if (u < 0 || v < 0 || u >= 12 || v >= 8) continue;
      auto cell = expected.index({static_cast<int64_t>(v), static_cast<int64_t>(u)});
      if (cell.item<float>() == 0 || x.z() < cell.item<float>()) cell.fill_(static_cast<float>(x.z()));
    }
    EXPECT_GT(expected.gt(0).sum().item<int64_t>(), 5);
    EXPECT_TRUE(at::allclose(depth, expected, 1e-5, 1e-5)) << c;
  }
  EXPECT_EQ(s.image(0, 1).sizes(), (at::IntArrayRef{3, 8, 12}));
  register_kitti_reader();
  EXPECT_EQ(open_scenes(reader("kitti", dir.path())).size(), 1u);
}

TEST(KittiReader, BadFilesAreErrorsNamingFileAndField) {
  ScratchDir dir;
  const auto fresh = [&](const std::function<void(SyntheticKitti&)>& edit) {
    fs::remove_all(dir.path());
    fs::create_directories(dir.path());
    SyntheticKitti ds(dir.path());
    edit(ds);
    ds.write();
    return ds;
  };
  const fs::path cam_file = dir / "2011_01_02/calib_cam_to_cam.txt";
  const auto open = [&] { return open_kitti(reader("kitti", dir.path())); };
  const auto drop_line = [](std::string& text, const std::string& key) {
    const auto at = text.find(key + ":");
    text.erase(at, text.find('\n', at) - at + 1);
  };
  fresh([&](SyntheticKitti& d) { drop_line(d.cam_to_cam, "P_rect_02"); });
  expect_error(open, cam_file.string(), "P_rect_02: required key is missing");
  fresh([](SyntheticKitti& d) { d.cam_to_cam.replace(d.cam_to_cam.find("-5 0 10 4 0 0 0 1 0"), 19, "-5 0 10 4 0 0 0 1"); });
  expect_error(open, cam_file.string(), "P_rect_03: expected 12 numbers, got 11");
  fresh([](SyntheticKitti& d) { d.cam_to_cam.replace(d.cam_to_cam.find("S_rect_03: 12 8"), 15, "S_rect_03: 12 eight"); });
  expect_error(open, cam_file.string(), "S_rect_03: 'eight' is not a number");
  fresh([](SyntheticKitti& d) { d.cam_to_cam += "garbage line\n"; });
  expect_error(open, cam_file.string(), "expected 'key: values'");
  fresh([](SyntheticKitti& d) { d.velo_to_cam = "R: 1 0 0 0 2 0 0 0 1\nT: 0 0 0\n"; });
  expect_error(open, (dir / "2011_01_02/calib_velo_to_cam.txt").string(), "R: is not a rotation matrix");
  fresh([&](SyntheticKitti& d) { drop_line(d.imu_to_velo, "T"); });
  expect_error(open, (dir / "2011_01_02/calib_imu_to_velo.txt").string(), "T: required key is missing");
  // OXTS, timestamps, velodyne.
  auto ds = fresh([](SyntheticKitti&) {});
  const fs::path oxts = ds.drive_dir() / "oxts/data" / frame_name(5, "txt");
  const std::string line = SyntheticKitti::oxts_line(5);
  write_bytes(oxts, line.substr(0, line.rfind(' ')) + "\n");
  expect_error(open, oxts.string(), "expected 30 values");
  write_bytes(oxts, "49.0 8.0 abc" + line.substr(line.find(" 116.0")) + "\n");
  expect_error(open, oxts.string(), "'abc' is not a number");
  write_bytes(oxts, line + "\n" + line + "\n");
  expect_error(open, oxts.string(), "found more lines");
  fs::remove(oxts);
  expect_error(open, oxts.string(), "OXTS record not found");
  const auto skipped = open_kitti(reader("kitti", dir.path(), {{"on_missing", "skip"}, {"frame_step", "1"}}));
  EXPECT_EQ(skipped.at(0)->info().frames.size(), 1u);  // frames 5 (gone) and 6 -> 6
  ds = fresh([](SyntheticKitti&) {});
  const fs::path stamps = ds.drive_dir() / "image_02/timestamps.txt";
  write_bytes(stamps, "2011-01-02 10:00:00.000000000\n2011-01-02 10:00\n");
  expect_error(open, stamps.string(), "line 2: expected 'YYYY-MM-DD HH:MM:SS.fraction'");
  ds = fresh([](SyntheticKitti&) {});
  const fs::path bin = ds.drive_dir() / "velodyne_points/data" / frame_name(5, "bin");
  const std::string scan = test::read_bytes(bin);
  write_bytes(bin, scan.substr(0, scan.size() - 6));
  const auto scene = open().at(0);
  expect_error([&] { scene->depth(0, 0); }, bin.string(), "not a multiple of 16");
  fs::remove(bin);
  expect_error(open, bin.string(), "velodyne scan not found");
  write_bytes(bin, scan);
  fs::remove(ds.drive_dir() / "image_03/data" / frame_name(5, "png"));
  expect_error(open, (ds.drive_dir() / "image_03/data" / frame_name(5, "png")).string(), "image not found");
  expect_error([&] { open_kitti(reader("kitti", dir.path(), {{"frame_step", "0"}})); }, dir.path().string(), "frame_step");
  expect_error([&] { open_kitti(reader("kitti", dir.path(), {{"frames", "1,x"}})); }, dir.path().string(), "frame numbers");
  expect_error([&] { open_kitti(reader("kitti", dir.path(), {{"depth", "lidar"}})); }, dir.path().string(), "auto, groundtruth or velodyne");
  expect_error([&] { open_kitti(reader("kitti", dir.path(), {{"depth_rot", "x"}})); }, dir.path().string(),
               "did you mean 'depth_root'");
}

TEST(DataKitti, CalibrationOfTheFixtureDate) {
  TRIG_REQUIRE_SHARED(raw, kKittiRaw);
  const fs::path date = raw / "2011_09_26";
  const auto calib = read_kitti_calibration(date);
  const auto p2 = calib_numbers(date / "calib_cam_to_cam.txt", "P_rect_02");
  const auto p3 = calib_numbers(date / "calib_cam_to_cam.txt", "P_rect_03");
  EXPECT_DOUBLE_EQ(calib.K[0](0, 0), 7.215377e+02);
  EXPECT_DOUBLE_EQ(calib.K[0](1, 1), 7.215377e+02);
  EXPECT_DOUBLE_EQ(calib.K[0](0, 2), 6.095593e+02);
  EXPECT_DOUBLE_EQ(calib.K[0](1, 2), 1.728540e+02);
  EXPECT_DOUBLE_EQ(calib.K[1](0, 2), p3[2]);
  EXPECT_EQ(calib.width[0], 1242);
  EXPECT_EQ(calib.height[0], 375);
  // The devkit projection P_rect_02 · R_rect_00 · T_velo_to_cam of a velodyne point.
  Eigen::Matrix<double, 3, 4> P;
  for (int i = 0; i < 12; ++i) P(i / 4, i % 4) = p2[i];
  const auto r0 = calib_numbers(date / "calib_cam_to_cam.txt", "R_rect_00");
  const auto R = calib_numbers(date / "calib_velo_to_cam.txt", "R");
  const auto T = calib_numbers(date / "calib_velo_to_cam.txt", "T");
  Eigen::Matrix4d R0 = Eigen::Matrix4d::Identity(), Tv = Eigen::Matrix4d::Identity();
  for (int i = 0; i < 9; ++i) {
    R0(i / 3, i % 3) = r0[i];
    Tv(i / 3, i % 3) = R[i];
  }
  Tv.topRightCorner<3, 1>() = Eigen::Vector3d(T[0], T[1], T[2]);
  const Eigen::Vector4d X(15.0, 2.0, -1.2, 1.0);
  const Eigen::Vector3d x = P * R0 * Tv * X;
  const Eigen::Vector4d c = calib.cam_from_velo[0] * X;
  EXPECT_NEAR(c.z(), x.z(), 1e-9);
  EXPECT_NEAR(calib.K[0](0, 0) * c.x() / c.z() + calib.K[0](0, 2), x.x() / x.z(), 1e-9);
  EXPECT_NEAR(calib.K[0](1, 1) * c.y() / c.z() + calib.K[0](1, 2), x.y() / x.z(), 1e-9);
  // Both colour cameras look forward along the IMU's x axis, ~0.54 m apart (the stereo baseline).
  for (size_t n = 0; n < 2; ++n) EXPECT_GT(calib.cam_from_imu[n].inverse()(0, 2), 0.99);
  const Eigen::Vector3d c2 = calib.cam_from_imu[0].inverse().topRightCorner<3, 1>();
  const Eigen::Vector3d c3 = calib.cam_from_imu[1].inverse().topRightCorner<3, 1>();
  EXPECT_NEAR((c2 - c3).norm(), 0.54, 0.01);
  EXPECT_GT(c2.y(), c3.y());  // image_02 is the left camera
}

TEST(DataKitti, OxtsPosesOfTheFixtureDrive) {
  TRIG_REQUIRE_SHARED(raw, kKittiRaw);
  const auto o = reader("kitti", raw, {{"frames", "0,1,2,3,4"}});
  const auto scene = open_kitti(o).at(0);
  const auto& info = scene->info();
  EXPECT_EQ(info.scene, kKittiDrive);
  ASSERT_EQ(info.frames.size(), 5u);
  EXPECT_LT((info.frames[0].world_from_ego - Eigen::Matrix4d::Identity()).cwiseAbs().maxCoeff(), 1e-9);
  // datasets.md §2.4: frames 0->4 advance 1.44, 2.75, 4.05, 5.48 m along x at vf ~ 13 m/s.
  const double expected[] = {0.0, 1.44, 2.75, 4.05, 5.48};
  for (size_t t = 0; t < 5; ++t) {
    const auto& T = info.frames[t].world_from_ego;
    EXPECT_TRUE(geometry::is_rigid(T, 1e-9));
    EXPECT_NEAR(T(0, 3), expected[t], 0.02) << t;
    EXPECT_LT(std::abs(T(1, 3)), 0.1) << t;
    EXPECT_LT(std::abs(T(2, 3)), 0.1) << t;
  }
  const auto packet = read_oxts_packet(raw / "2011_09_26" / kKittiDrive / "oxts/data/0000000000.txt");
  EXPECT_DOUBLE_EQ(packet.lat(), 49.015003823272);
  EXPECT_NEAR(packet.vf(), 13.17, 0.01);
  // 2011-09-26 13:02:25.961661696 (image_02/timestamps.txt, line 1), read as UTC.
  EXPECT_EQ(info.frames[0].timestamp_us, 1317042145961661);
  EXPECT_NEAR((info.frames[4].timestamp_us - info.frames[0].timestamp_us) * 1e-6, 0.41, 0.02);
  // Images and velodyne depth of those frames.
  for (size_t c = 0; c < 2; ++c) {
    EXPECT_EQ(scene->image(4, c).sizes(), (at::IntArrayRef{3, 375, 1242}));
    EXPECT_FALSE(scene->has_official_depth(4, c));
    const auto d = scene->depth(4, c);
    const int64_t n = d.gt(0).sum().item<int64_t>();
    EXPECT_GT(n, 10000);
    EXPECT_LT(n, 40000);
    EXPECT_GT(d.masked_select(d > 0).min().item<float>(), 1.f);
    EXPECT_LT(d.max().item<float>(), 150.f);
  }
}

TEST(DataKitti, DefaultSamplingNeedsOxtsTheFixtureLacks) {
  TRIG_REQUIRE_SHARED(raw, kKittiRaw);
  // 108 frames -> 5, 10, ..., 100; the fixture has OXTS for frames 0-4 only.
  expect_error([&] { open_kitti(reader("kitti", raw)); },
               (raw / "2011_09_26" / kKittiDrive / "oxts/data/0000000005.txt").string(), "OXTS record not found");
  const auto kept = open_kitti(reader("kitti", raw, {{"frame_step", "1"}, {"edge_frames", "0"}, {"on_missing", "skip"}}));
  ASSERT_EQ(kept.size(), 1u);
  EXPECT_EQ(kept[0]->info().frames.size(), 5u);
  EXPECT_EQ(kept[0]->frame_number(4), 4);
}

TEST(DataKitti, OfficialDepthAgreesWithTheVelodyneProjection) {
  TRIG_REQUIRE_SHARED(raw, kKittiRaw);
  TRIG_REQUIRE_SHARED(depth_root, kKittiDepth);
  const auto calib = read_kitti_calibration(raw / "2011_09_26");
  const fs::path drive = raw / "2011_09_26" / kKittiDrive;
  for (const int64_t frame : {5, 25, 85}) {
    for (size_t c = 0; c < 2; ++c) {
      const fs::path png = depth_root / "train" / kKittiDrive / "proj_depth/groundtruth" / kitti_camera_names()[c] /
                           frame_name(frame, "png");
      const auto gt = io::read_depth_png(png);
      ASSERT_EQ(gt.sizes(), (at::IntArrayRef{375, 1242}));
      const auto velo = kitti_velodyne_depth(drive / "velodyne_points/data" / frame_name(frame, "bin"), calib, c);
      const auto both = gt.gt(0) & velo.gt(0);
      const int64_t n = both.sum().item<int64_t>();
      EXPECT_GT(n, 4000) << frame << " " << c;
      const double ratio = median_of_valid(velo.masked_select(both) / gt.masked_select(both));
      EXPECT_NEAR(ratio, 1.0, 0.005) << frame << " " << c;
      if (frame == 5 && c == 0) {
        // datasets.md §2.5: 90 839 valid pixels, median 13.8 m.
        EXPECT_EQ(gt.gt(0).sum().item<int64_t>(), 90839);
        EXPECT_NEAR(median_of_valid(gt), 13.8, 0.1);
        // The official maps put a point at (u, v) into pixel (floor(u), floor(v)), half a pixel off
        // the rounding of trig/data/lidar.h (which the velodyne fallback uses, hence a median ratio
        // of ~1.003 on the ground at this frame). With truncation the projection reproduces
        // datasets.md §2.3 exactly: 7 953 common pixels, median ratio 1.0003.
        Eigen::Matrix3d K_floor = calib.K[c];
        K_floor(0, 2) -= 0.5;
        K_floor(1, 2) -= 0.5;
        const auto pts = read_kitti_velodyne(drive / "velodyne_points/data" / frame_name(frame, "bin"));
        const auto floor_depth = depth_from_points(transform_points(calib.cam_from_velo[c], pts.narrow(1, 0, 3)), K_floor, 1242, 375);
        const auto common = gt.gt(0) & floor_depth.gt(0);
        EXPECT_EQ(common.sum().item<int64_t>(), 7953);
        EXPECT_NEAR(median_of_valid(floor_depth.masked_select(common) / gt.masked_select(common)), 1.0003, 0.0001);
      }
    }
  }
}

TEST(DataKitti, SceneReadsTheOfficialDepthWherePresent) {
  TRIG_REQUIRE_SHARED(raw, kKittiRaw);
  TRIG_REQUIRE_SHARED(depth_root, kKittiDepth);
  // A copy of the drive (links to the fixture) with an OXTS record for frame 5, the first frame
  // that has official depth.
  ScratchDir dir;
  const fs::path src = raw / "2011_09_26", dst = dir / "2011_09_26";
  fs::create_directories(dst / kKittiDrive / "oxts/data");
  for (const char* f : {"calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"}) fs::create_symlink(src / f, dst / f);
  for (const char* d : {"image_02", "image_03", "velodyne_points"}) fs::create_directory_symlink(src / kKittiDrive / d, dst / kKittiDrive / d);
  for (int f = 0; f < 5; ++f) {
    fs::copy_file(src / kKittiDrive / "oxts/data" / frame_name(f, "txt"), dst / kKittiDrive / "oxts/data" / frame_name(f, "txt"));
  }
  fs::copy_file(src / kKittiDrive / "oxts/data" / frame_name(4, "txt"), dst / kKittiDrive / "oxts/data" / frame_name(5, "txt"));
  const auto scene =
      open_kitti(reader("kitti", dir.path(), {{"frames", "4,5"}, {"depth_root", depth_root.string()}})).at(0);
  EXPECT_FALSE(scene->has_official_depth(0, 0));
  for (size_t c = 0; c < 2; ++c) {
    ASSERT_TRUE(scene->has_official_depth(1, c));
    const fs::path png = depth_root / "train" / kKittiDrive / "proj_depth/groundtruth" / kitti_camera_names()[c] / frame_name(5, "png");
    EXPECT_EQ(scene->depth_source(1, c), png);
    EXPECT_TRUE(at::equal(scene->depth(1, c), io::read_depth_png(png)));
  }
  expect_error(
      [&] { open_kitti(reader("kitti", dir.path(), {{"frames", "4,5"}, {"depth", "groundtruth"}, {"depth_root", depth_root.string()}})); },
      (depth_root / "train" / kKittiDrive / "proj_depth/groundtruth/image_02/0000000004.png").string(), "not found");
  // With depth=velodyne the scan is projected even where the PNG exists.
  const auto velo =
      open_kitti(reader("kitti", dir.path(), {{"frames", "5"}, {"depth", "velodyne"}, {"depth_root", depth_root.string()}})).at(0);
  EXPECT_FALSE(velo->has_official_depth(0, 0));
}

// ================================================================================================
// OpenScene: numpy pickles, .pcd, undistortion
// ================================================================================================

constexpr const char* kOpenSceneFixture = "fixtures/openscene/SYNTHETIC_structure_only";
constexpr const char* kLogName = "2099.01.01.00.00.00_veh-00_00000_00001";

using io::PickleValue;

std::string f64_bytes(const std::vector<double>& v, bool big = false) {
  std::string out(v.size() * 8, '\0');
  for (size_t i = 0; i < v.size(); ++i) {
    char b[8];
    std::memcpy(b, &v[i], 8);
    if (big) std::reverse(b, b + 8);
    std::memcpy(&out[i * 8], b, 8);
  }
  return out;
}

PickleValue np_dtype(const std::string& descr) {
  return PickleValue::object("numpy", "dtype", {PickleValue::string(descr), PickleValue::boolean(false), PickleValue::boolean(true)});
}

PickleValue np_frombuffer(const std::string& bytes, const std::string& descr, std::vector<int64_t> shape, const std::string& order) {
  PickleValue::Items dims;
  for (auto d : shape) dims.push_back(PickleValue::integer(d));
  return PickleValue::object("numpy.core.numeric", "_frombuffer",
                             {PickleValue::bytes(bytes), np_dtype(descr), PickleValue::tuple(dims), PickleValue::string(order)});
}

TEST(OpenScenePickle, ArraysFromBuffersListsAndScalars) {
  const auto a = to_numpy_array(np_frombuffer(f64_bytes({1, 2, 3, 4, 5, 6}), "f8", {2, 3}, "C"), "f.pkl", "x");
  EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(a.dtype, "f8");
  EXPECT_EQ(a.values, (std::vector<double>{1, 2, 3, 4, 5, 6}));
  // Fortran order is returned in C order; big-endian data is swapped.
  const auto f = to_numpy_array(np_frombuffer(f64_bytes({1, 4, 2, 5, 3, 6}, true), ">f8", {2, 3}, "F"), "f.pkl", "x");
  EXPECT_EQ(f.values, (std::vector<double>{1, 2, 3, 4, 5, 6}));
  std::string i4(12, '\0');
  const int32_t ints[3] = {-7, 0, 123456};
  std::memcpy(&i4[0], ints, 12);
  EXPECT_EQ(to_numpy_array(np_frombuffer(i4, "<i4", {3}, "C"), "f.pkl", "x").values, (std::vector<double>{-7, 0, 123456}));
  const auto m = to_matrix(PickleValue::list({PickleValue::list({PickleValue::real(1), PickleValue::integer(2)}),
                                              PickleValue::list({PickleValue::real(3), PickleValue::real(4.5)})}),
                           "f.pkl", "x", 2, 2);
  EXPECT_EQ(m(1, 1), 4.5);
  EXPECT_EQ(to_matrix(PickleValue::list({PickleValue::real(1), PickleValue::real(0), PickleValue::real(0), PickleValue::real(0)}),
                      "f.pkl", "q", 4, 1)(0, 0),
            1.0);
  const auto scalar = to_numpy_array(
      PickleValue::object("numpy.core.multiarray", "scalar", {np_dtype("i8"), PickleValue::bytes(std::string("\xa9\0\0\0\0\0\0\0", 8))}),
      "f.pkl", "n");
  EXPECT_TRUE(scalar.shape.empty());
  EXPECT_EQ(scalar.values, (std::vector<double>{169}));
  // Errors name the file and field.
  expect_error([] { to_numpy_array(np_frombuffer(f64_bytes({1, 2, 3}), "f8", {2, 2}, "C"), "f.pkl", "cams.K"); }, "f.pkl",
               "cams.K: numpy data has 24 bytes, but 4 elements of f8 need 32");
  expect_error([] { to_numpy_array(np_frombuffer("", "c16", {0}, "C"), "f.pkl", "x"); }, "f.pkl", "unsupported");
  // Item sizes from the file are bounded before they are summed or multiplied.
  expect_error([] { to_numpy_array(np_frombuffer("", "<U99999999999999999999", {1}, "C"), "f.pkl", "x"); }, "f.pkl",
               "item size has more than 6 digits");
  expect_error([] { to_numpy_array(np_frombuffer("", "f8", {int64_t(1) << 31, int64_t(1) << 31}, "C"), "f.pkl", "x"); }, "f.pkl",
               "implausibly large");
  expect_error([] { to_matrix(np_frombuffer(f64_bytes({1, 2, 3}), "f8", {3}, "C"), "f.pkl", "t", 4, 1); }, "f.pkl",
               "t: expected a numeric array of shape (4,), got shape (3,) of f8");
  expect_error([] { to_numpy_array(PickleValue::string("x"), "f.pkl", "y"); }, "f.pkl", "expected a numpy array, got str");
  expect_error(
      [] {
        to_numpy_array(PickleValue::list({PickleValue::list({PickleValue::real(1)}), PickleValue::list({})}), "f.pkl", "r");
      },
      "f.pkl", "ragged");
  expect_error([] { to_matrix(PickleValue::list({PickleValue::real(NAN)}), "f.pkl", "n", 1, 1); }, "f.pkl", "non-finite");
}

TEST(OpenScenePickle, UnpicklerRefusesWhatIsNotWhitelisted) {
  ScratchDir dir;
  // pickle.dumps(os.system) in protocol 2 style: GLOBAL 'os system', STOP.
  write_bytes(dir / "evil.pkl", std::string("\x80\x02") + "cos\nsystem\nq\x00.");
  expect_error([&] { read_numpy_pickle(dir / "evil.pkl"); }, (dir / "evil.pkl").string(), "global 'os.system' is not allowed");
  // Calling numpy.ndarray directly (only _reconstruct may receive it) is refused too.
  write_bytes(dir / "call.pkl", std::string("\x80\x02") + "cnumpy\nndarray\n)R.");
  expect_error([&] { read_numpy_pickle(dir / "call.pkl"); }, (dir / "call.pkl").string(), "numpy.ndarray");
  write_bytes(dir / "cut.pkl", std::string("\x80\x02]q\x00(X\x05\x00\x00\x00to"));
  expect_error([&] { read_numpy_pickle(dir / "cut.pkl"); }, (dir / "cut.pkl").string(), "truncated");
  // Not a list of frames / an empty log.
  fs::create_directories(dir / "logs");
  write_bytes(dir / "logs/a.pkl", std::string("\x80\x02}q\x00.", 6));
  const auto o = reader("openscene", dir.path(), {{"logs", (dir / "logs").string()}, {"sensor_blobs", dir.path().string()}});
  expect_error([&] { open_openscene(o); }, (dir / "logs/a.pkl").string(), "expected a list of per-frame dicts, got dict");
  write_bytes(dir / "logs/a.pkl", std::string("\x80\x02]q\x00.", 6));
  expect_error([&] { open_openscene(o); }, (dir / "logs/a.pkl").string(), "no frames");
  write_bytes(dir / "logs/a.pkl", std::string("\x80\x02]q\x00}q\x01" "a.", 10));
  expect_error([&] { open_openscene(o); }, (dir / "logs/a.pkl").string(), "[0].token: required key is missing");
}

// ---- .pcd ------------------------------------------------------------------------------------------

std::string pcd_header(const std::string& data, int64_t points, int64_t width = -1, const std::string& extra = "") {
  std::ostringstream h;
  h << "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z intensity ring\nSIZE 4 4 4 4 2\n"
    << "TYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH " << (width < 0 ? points : width) << "\nHEIGHT 1\n" << extra
    << "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS " << points << "\nDATA " << data << "\n";
  return h.str();
}

std::string pcd_binary_records(const std::vector<std::array<float, 4>>& pts) {
  std::string out;
  for (size_t i = 0; i < pts.size(); ++i) {
    out.append(reinterpret_cast<const char*>(pts[i].data()), 16);
    const uint16_t ring = static_cast<uint16_t>(i * 7);
    out.append(reinterpret_cast<const char*>(&ring), 2);
  }
  return out;
}

TEST(PcdReader, BinaryAndAsciiGiveTheSamePoints) {
  ScratchDir dir;
  const std::vector<std::array<float, 4>> pts = {{1.5f, -2.25f, 0.5f, 10.f}, {20.f, 3.f, -1.f, 255.f}, {-4.f, 0.f, 2.f, 0.f}};
  write_bytes(dir / "b.pcd", pcd_header("binary", 3) + pcd_binary_records(pts) + std::string(5, '\0'));  // padding is ignored
  std::string ascii;
  for (size_t i = 0; i < pts.size(); ++i) {
    std::ostringstream l;
    l << pts[i][0] << " " << pts[i][1] << " " << pts[i][2] << " " << pts[i][3] << " " << i * 7 << "\n";
    ascii += l.str();
  }
  write_bytes(dir / "a.pcd", pcd_header("ascii", 3) + ascii);
  const auto b = read_pcd(dir / "b.pcd"), a = read_pcd(dir / "a.pcd");
  EXPECT_EQ(b.fields, (std::vector<std::string>{"x", "y", "z", "intensity", "ring"}));
  ASSERT_EQ(b.data.sizes(), (at::IntArrayRef{3, 5}));
  EXPECT_TRUE(at::equal(a.data, b.data));
  EXPECT_EQ(b.data[1][4].item<double>(), 7.0);
  EXPECT_EQ(b.data[0][1].item<double>(), -2.25);
  const auto xyz = b.xyz();
  EXPECT_EQ(xyz.sizes(), (at::IntArrayRef{3, 3}));
  EXPECT_EQ(xyz[1][0].item<double>(), 20.0);
  // COUNT > 1 and signed/8-byte types.
  std::string h = "VERSION .7\nFIELDS x y z rgb\nSIZE 8 8 8 1\nTYPE F F F I\nCOUNT 1 1 1 3\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary\n";
  std::string rec = f64_bytes({1, 2, 3}) + std::string("\xff\x02\x80", 3);
  write_bytes(dir / "c.pcd", h + rec);
  const auto c = read_pcd(dir / "c.pcd");
  EXPECT_EQ(c.fields, (std::vector<std::string>{"x", "y", "z", "rgb_0", "rgb_1", "rgb_2"}));
  EXPECT_EQ(c.data[0][3].item<double>(), -1.0);
  EXPECT_EQ(c.data[0][5].item<double>(), -128.0);
  EXPECT_EQ(c.data[0][2].item<double>(), 3.0);
}

TEST(PcdReader, BadFilesAreErrorsNamingFileAndField) {
  ScratchDir dir;
  const fs::path f = dir / "bad.pcd";
  const std::vector<std::array<float, 4>> pts(10, {1.f, 2.f, 3.f, 4.f});
  const auto check = [&](const std::string& bytes, const std::string& word) {
    write_bytes(f, bytes);
    expect_error([&] { read_pcd(f); }, f.string(), word);
  };
  // The header lies about the point count (binary and ascii).
  check(pcd_header("binary", 100) + pcd_binary_records(pts), "POINTS: the header says 100 points of 18 bytes but only 180");
  check(pcd_header("binary", 10) + pcd_binary_records(pts).substr(0, 170), "truncated");
  check(pcd_header("ascii", 3) + "1 2 3 4 5\n1 2 3 4 5\n" + std::string(20, '\n'),
        "the header says 3 points but the data has 2 lines");
  // Before allocating: every ascii value needs a digit and a separator.
  check(pcd_header("ascii", 1000) + "1 2 3 4 5\n", "the header says 1000 points of 5 values but only 10 bytes of data follow (room for 1 points)");
  check(pcd_header("ascii", 1) + "1 2 3 4 5\n1 2 3 4 5\n", "more lines");
  check(pcd_header("ascii", 1) + "1 2 3 4\n" + std::string(4, '\n'), "point 0: has 4 values, expected 5");
  check(pcd_header("ascii", 1) + "1 2 x 4 5\n", "'x' is not a number");
  check(pcd_header("binary", 10, 5) + pcd_binary_records(pts), "POINTS 10 differs from WIDTH x HEIGHT = 5 x 1");
  check(pcd_header("binary_compressed", 10) + pcd_binary_records(pts), "binary_compressed");
  check(pcd_header("binary", 1).substr(0, 60), "ends before its DATA line");
  check("VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nDATA ascii\n1 2 3\n", "one entry per field");
  check("FIELDS x y z\nSIZE 4 4 3\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nDATA ascii\n1 2 3\n", "unsupported type F of size 3");
  check("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nVIEWPOINT 1 0 0 1 0 0 0\nDATA ascii\n1 2 3\n", "VIEWPOINT");
  // A fuzz finding: a COUNT of 2^63 made a column name per count (runaway memory); now a limit.
  check("FIELDS x y z n\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 9223372036854775807\nWIDTH 1\nHEIGHT 1\nDATA binary\n",
        "COUNT: field 'n' has count 9223372036854775807, more than the 4096 accepted");
  check("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nCOLOR 3\nDATA ascii\n1 2 3\n", "unknown PCD header line");
  check("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH -1\nHEIGHT 1\nDATA ascii\n1 2 3\n", "not a non-negative integer");
  write_bytes(f, "FIELDS a b c\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nDATA ascii\n1 2 3\n");
  const auto cloud = read_pcd(f);
  expect_error([&] { cloud.xyz(f.string()); }, f.string(), "no 'x' field");
}

TEST(PcdReader, EveryTruncationIsAnErrorNeverACrash) {
  ScratchDir dir;
  const std::vector<std::array<float, 4>> pts = {{1.5f, -2.25f, 0.5f, 10.f}, {20.f, 3.f, -1.f, 255.f}};
  const std::string binary = pcd_header("binary", 2) + pcd_binary_records(pts);
  const std::string ascii = pcd_header("ascii", 2) + "1.5 -2.25 0.5 10 0\n20 3 -1 255 7\n";
  for (const std::string* whole : {&binary, &ascii}) {
    for (size_t n = 0; n < whole->size(); ++n) {
      const fs::path f = dir / ("cut_" + std::to_string(n) + ".pcd");
      write_bytes(f, whole->substr(0, n));
      try {
        const auto cloud = read_pcd(f);
        EXPECT_EQ(cloud.data.size(0), 2);  // a cut inside the last number of an ascii file still parses
      } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find(f.string()), std::string::npos) << e.what();
      }
    }
  }
}

// ---- undistortion -------------------------------------------------------------------------------

Eigen::Matrix<double, 5, 1> nuplan_like_distortion() {
  Eigen::Matrix<double, 5, 1> d;
  d << -0.356, 0.172, 0.0012, -0.0008, -0.045;
  return d;
}

TEST(OpenSceneUndistortion, RoundTripAndOptimalMatrix) {
  const auto d = nuplan_like_distortion();
  for (const Eigen::Vector2d& p : {Eigen::Vector2d(0.3, -0.2), Eigen::Vector2d(-0.55, 0.31), Eigen::Vector2d(0, 0)}) {
    const Eigen::Vector2d back = undistort_normalized(distort_normalized(p, d), d, 20);
    EXPECT_LT((back - p).norm(), 1e-6);
  }
  Eigen::Matrix3d K;
  K << 1545, 0, 960, 0, 1540, 560, 0, 0, 1;
  const auto u = make_undistortion(K, d, 1920, 1080, "crop");
  // Checked against OpenCV 4.6 (cv::getOptimalNewCameraMatrix(K, D, size, 0, size, &roi)):
  // fx 1316.8029, fy 1468.8422, cx 956.8456, cy 562.2277, ROI 1919x1079 at (0, 0).
  EXPECT_NEAR(u.K_out(0, 0), 1316.8029, 2e-3);
  EXPECT_NEAR(u.K_out(1, 1), 1468.8422, 2e-3);
  EXPECT_NEAR(u.K_out(0, 2), 956.8456, 2e-3);
  EXPECT_NEAR(u.K_out(1, 2), 562.2277, 2e-3);
  EXPECT_EQ(u.out_width, 1919);
  EXPECT_EQ(u.out_height, 1079);
  EXPECT_FALSE(u.identity);
  const auto keep = make_undistortion(K, d, 1920, 1080, "keep_k");
  EXPECT_EQ(keep.K_out, K);
  EXPECT_EQ(keep.out_width, 1920);
  const auto none = make_undistortion(K, Eigen::Matrix<double, 5, 1>::Zero(), 1920, 1080, "crop");
  EXPECT_TRUE(none.identity);
  EXPECT_EQ(none.K_out, K);
  EXPECT_EQ(none.out_height, 1080);
  expect_error([&] { make_undistortion(K, d, 1920, 1080, "none"); }, "", "not zero");
}

TEST(OpenSceneUndistortion, UndistortedPixelsSeeTheirPinholeRays) {
  // A small camera whose distorted image stores, per pixel, the ray (x/z, y/z) it sees; after
  // undistortion every pixel must hold the ray of the new pinhole K.
  const auto d = nuplan_like_distortion();
  Eigen::Matrix3d K;
  K << 150, 0, 80, 0, 150, 45, 0, 0, 1;
  const int64_t W = 160, H = 90;
  auto img = at::zeros({3, H, W}, at::kFloat);
  auto acc = img.accessor<float, 3>();
  for (int64_t v = 0; v < H; ++v) {
    for (int64_t c = 0; c < W; ++c) {
      const auto n = undistort_normalized({(c - K(0, 2)) / K(0, 0), (v - K(1, 2)) / K(1, 1)}, d, 20);
      acc[0][v][c] = static_cast<float>(n.x());
      acc[1][v][c] = static_cast<float>(n.y());
    }
  }
  const auto u = make_undistortion(K, d, W, H, "crop");
  const auto out = undistort_image(img, u);
  ASSERT_EQ(out.sizes(), (at::IntArrayRef{3, u.out_height, u.out_width}));
  auto o = out.accessor<float, 3>();
  double worst = 0;
  for (int64_t v = 2; v < u.out_height - 2; ++v) {
    for (int64_t c = 2; c < u.out_width - 2; ++c) {
      const double x = (c - u.K_out(0, 2)) / u.K_out(0, 0), y = (v - u.K_out(1, 2)) / u.K_out(1, 1);
      worst = std::max(worst, std::max(std::abs(o[0][v][c] - x), std::abs(o[1][v][c] - y)));
    }
  }
  // Bilinear sampling of a smooth field: error far below one pixel's ray step (1/150).
  EXPECT_LT(worst, 1e-3);
  expect_error([&] { undistort_image(at::zeros({3, 10, 10}), u, "x.jpg"); }, "x.jpg", "the calibration expects");
}

// ---- the synthetic OpenScene pickles -----------------------------------------------------------

ReaderOptions openscene_fixture(const fs::path& pkl, const fs::path& blobs, std::map<std::string, std::string> extra = {}) {
  extra["logs"] = pkl.string();
  extra["sensor_blobs"] = blobs.string();
  if (extra.count("check_files") == 0) extra["check_files"] = "false";
  return reader("openscene", pkl.parent_path(), extra);
}

TEST(DataOpenScene, PickleBecomesSceneMetadata) {
  TRIG_REQUIRE_SHARED(dir, kOpenSceneFixture);
  ScratchDir blobs;
  std::vector<SceneInfo> infos;
  for (const char* name : {"openscene_like_protocol5.pkl", "openscene_like_protocol2.pkl"}) {
    SCOPED_TRACE(name);
    const auto scenes = open_openscene(openscene_fixture(dir / name, blobs.path()));
    ASSERT_EQ(scenes.size(), 1u);
    const auto& s = *scenes[0];
    const auto& info = s.info();
    EXPECT_EQ(info.dataset, "openscene");
    EXPECT_EQ(info.scene, "log-0000-scene-0000");
    EXPECT_EQ(s.log_name(), kLogName);
    ASSERT_EQ(info.cameras.size(), 8u);
    const std::vector<std::string> order = {"CAM_F0", "CAM_B0", "CAM_L0", "CAM_L1", "CAM_L2", "CAM_R0", "CAM_R1", "CAM_R2"};
    ASSERT_EQ(info.frames.size(), 2u);
    for (size_t c = 0; c < 8; ++c) {
      const auto& cam = info.cameras[c];
      EXPECT_EQ(cam.name, order[c]);
      EXPECT_EQ(cam.width, 1920);  // zero distortion: no undistortion crop
      EXPECT_EQ(cam.height, 1080);
      EXPECT_DOUBLE_EQ(cam.K(0, 0), 1545.0);
      EXPECT_DOUBLE_EQ(cam.K(0, 2), 960.0);
      EXPECT_DOUBLE_EQ(cam.K(1, 2), 560.0);
      EXPECT_TRUE(s.undistortion(c).identity);
      // ego_from_cam = lidar2ego · sensor2lidar (identity rotations, lidar at (1.5, 0, 1.8)).
      Eigen::Matrix4d expected = Eigen::Matrix4d::Identity();
      expected.topRightCorner<3, 1>() = Eigen::Vector3d(1.5, 0, 1.8);
      EXPECT_LT((cam.ego_from_cam - expected).cwiseAbs().maxCoeff(), 1e-12);
      EXPECT_EQ(s.image_path(1, c), blobs.path() / kLogName / order[c] / "0000000000000001.jpg");
    }
    EXPECT_EQ(info.frames[0].timestamp_us, 4070908800000000);
    EXPECT_EQ(info.frames[1].timestamp_us, 4070908800500000);
    EXPECT_EQ(Eigen::Vector3d(info.frames[0].world_from_ego.topRightCorner<3, 1>()), Eigen::Vector3d(100, 200, 0));
    EXPECT_EQ(Eigen::Vector3d(info.frames[1].world_from_ego.topRightCorner<3, 1>()), Eigen::Vector3d(101, 200, 0));
    EXPECT_EQ(s.frame_token(1), "0000000000000001");
    EXPECT_EQ(s.lidar_path(0), blobs.path() / kLogName / "MergedPointCloud" / "0000000000000000.pcd");
    infos.push_back(info);
  }
  // Both protocols describe the same scene.
  for (size_t t = 0; t < 2; ++t) EXPECT_EQ(infos[0].frames[t].world_from_ego, infos[1].frames[t].world_from_ego);
  // Missing sensor files are errors naming the pickle field (check_files defaults to true).
  expect_error([&] { open_openscene(openscene_fixture(dir / "openscene_like_protocol5.pkl", blobs.path(), {{"check_files", "true"}})); },
               (dir / "openscene_like_protocol5.pkl").string(), "[0].lidar_path: file not found");
  register_openscene_reader();
  EXPECT_EQ(open_scenes(openscene_fixture(dir / "openscene_like_protocol2.pkl", blobs.path())).size(), 1u);
  expect_error([&] { open_openscene(reader("openscene", dir)); }, dir.string(), "set subset");
}

TEST(DataOpenScene, NumpyValuesOfTheFixturePickles) {
  TRIG_REQUIRE_SHARED(dir, kOpenSceneFixture);
  for (const char* name : {"openscene_like_protocol5.pkl", "openscene_like_protocol2.pkl"}) {
    SCOPED_TRACE(name);
    const std::string file = (dir / name).string();
    const auto log = read_numpy_pickle(dir / name);
    const auto& frame = log.as_list().at(0);
    const auto can_bus = to_numpy_array(*frame.find("can_bus"), file, "can_bus");
    EXPECT_EQ(can_bus.shape, (std::vector<int64_t>{18}));
    EXPECT_EQ(can_bus.values[0], 100.0);
    EXPECT_EQ(can_bus.values[3], 1.0);
    EXPECT_EQ(can_bus.values[7], 0.1);
    EXPECT_EQ(can_bus.values[10], 5.0);
    EXPECT_EQ(can_bus.values[15], 0.01);
    const auto cmd = to_numpy_array(*frame.find("driving_command"), file, "driving_command");
    EXPECT_EQ(cmd.dtype, "i8");
    EXPECT_EQ(cmd.values, (std::vector<double>{0, 1, 0, 0}));
    const auto& anns = *frame.find("anns");
    const auto names = to_numpy_array(*anns.find("gt_names"), file, "anns.gt_names");
    EXPECT_EQ(names.dtype, "U10");
    EXPECT_EQ(names.strings, (std::vector<std::string>{"vehicle", "pedestrian"}));
    EXPECT_EQ(to_numpy_array(*anns.find("gt_boxes"), file, "gt_boxes").shape, (std::vector<int64_t>{2, 7}));
    const auto l2g = to_matrix(*frame.find("lidar2global"), file, "lidar2global", 4, 4);
    EXPECT_EQ(l2g(0, 3), 101.5);
    EXPECT_EQ(l2g(2, 3), 1.8);
  }
}

// Rewrites the protocol-5 fixture so that every camera has lens distortion: each 40-byte
// BYTEARRAY8 (the (5,) float64 `distortion` arrays; no other array has that size) gets
// k1 = -0.25, k2 = 0.05, p1 = 0.001, p2 = -0.002, k3 = 0.
std::string with_distortion(std::string bytes, int* replaced) {
  const std::string zeros(40, '\0');
  std::string head = "\x96";
  head += std::string("\x28\0\0\0\0\0\0\0", 8);
  const std::string coeffs = f64_bytes({-0.25, 0.05, 0.001, -0.002, 0.0});
  *replaced = 0;
  for (size_t at = bytes.find(head + zeros); at != std::string::npos; at = bytes.find(head + zeros, at + 1)) {
    bytes.replace(at + head.size(), 40, coeffs);
    ++*replaced;
  }
  return bytes;
}

TEST(DataOpenScene, DistortedCamerasAreUndistortedConsistently) {
  TRIG_REQUIRE_SHARED(dir, kOpenSceneFixture);
  ScratchDir tmp;
  int replaced = 0;
  write_bytes(tmp / "log.pkl", with_distortion(test::read_bytes(dir / "openscene_like_protocol5.pkl"), &replaced));
  ASSERT_EQ(replaced, 16);  // 8 cameras x 2 frames
  const fs::path blobs = tmp / "blobs";
  const auto scene = open_openscene(openscene_fixture(tmp / "log.pkl", blobs)).at(0);
  const auto& cam = scene->info().cameras[0];
  Eigen::Matrix<double, 5, 1> d;
  d << -0.25, 0.05, 0.001, -0.002, 0.0;
  Eigen::Matrix3d K;
  K << 1545, 0, 960, 0, 1545, 560, 0, 0, 1;
  const auto u = make_undistortion(K, d, 1920, 1080, "crop");
  EXPECT_EQ(cam.K, u.K_out);
  EXPECT_EQ(cam.width, 1919);
  EXPECT_EQ(cam.height, 1079);
  // Image: decoded, undistorted to the camera's declared size.
  const fs::path jpg = scene->image_path(0, 0);
  fs::create_directories(jpg.parent_path());
  io::write_image(jpg, at::full({3, 1080, 1920}, 0.5));
  const auto img = scene->image(0, 0);
  EXPECT_EQ(img.sizes(), (at::IntArrayRef{3, 1079, 1919}));
  EXPECT_NEAR(img.index({at::indexing::Slice(), 540, 960}).mean().item<float>(), 0.5f, 0.01f);
  io::write_image(jpg, at::full({3, 720, 1280}, 0.5));
  expect_error([&] { scene->image(0, 0); }, jpg.string(), "expected 1920x1080");
  // Depth: a binary .pcd in the lidar frame (= camera frame here), projected with the undistorted K.
  const std::vector<std::array<float, 4>> pts = {{0.f, 0.f, 10.f, 1.f}, {2.f, -1.f, 20.f, 1.f}, {-3.f, 1.f, 8.f, 1.f},
                                                 {0.f, 0.f, 0.5f, 1.f}, {0.f, 0.f, 200.f, 1.f}};
  fs::create_directories(scene->lidar_path(0).parent_path());
  write_bytes(scene->lidar_path(0), pcd_header("binary", 5) + pcd_binary_records(pts));
  const auto depth = scene->depth(0, 0);
  ASSERT_EQ(depth.sizes(), (at::IntArrayRef{1079, 1919}));
  EXPECT_EQ(depth.gt(0).sum().item<int64_t>(), 3);  // 0.5 m and 200 m are outside (1, 150)
  for (size_t k = 0; k < 3; ++k) {
    const double uu = std::round(cam.K(0, 0) * pts[k][0] / pts[k][2] + cam.K(0, 2));
    const double vv = std::round(cam.K(1, 1) * pts[k][1] / pts[k][2] + cam.K(1, 2));
    EXPECT_FLOAT_EQ(depth[static_cast<int64_t>(vv)][static_cast<int64_t>(uu)].item<float>(), pts[k][2]);
  }
  // The same point, seen through the distorted lens, lands where the undistortion map samples.
  const Eigen::Vector2d n(2.0 / 20.0, -1.0 / 20.0);
  const Eigen::Vector2d dn = distort_normalized(n, d);
  const double ud = K(0, 0) * dn.x() + K(0, 2), vd = K(1, 1) * dn.y() + K(1, 2);
  const double uo = cam.K(0, 0) * n.x() + cam.K(0, 2), vo = cam.K(1, 1) * n.y() + cam.K(1, 2);
  const auto back = distort_normalized({(uo - cam.K(0, 2)) / cam.K(0, 0), (vo - cam.K(1, 2)) / cam.K(1, 1)}, d);
  EXPECT_NEAR(K(0, 0) * back.x() + K(0, 2), ud, 1e-9);
  EXPECT_NEAR(K(1, 1) * back.y() + K(1, 2), vd, 1e-9);
  // undistort=keep_k keeps K and size; none refuses non-zero coefficients.
  const auto keep = open_openscene(openscene_fixture(tmp / "log.pkl", blobs, {{"undistort", "keep_k"}})).at(0);
  EXPECT_EQ(keep->info().cameras[3].K, K);
  expect_error([&] { open_openscene(openscene_fixture(tmp / "log.pkl", blobs, {{"undistort", "none"}})); },
               (tmp / "log.pkl").string(), "[0].cams.CAM_F0.distortion");
}

TEST(DataOpenScene, BadPicklesAreErrorsNamingFileAndField) {
  TRIG_REQUIRE_SHARED(dir, kOpenSceneFixture);
  ScratchDir tmp;
  const std::string p2 = test::read_bytes(dir / "openscene_like_protocol2.pkl");
  const fs::path f = tmp / "log.pkl";
  const auto open = [&] { open_openscene(openscene_fixture(f, tmp.path())); };
  const auto replace_all = [](std::string s, const std::string& from, const std::string& to) {
    for (size_t at = s.find(from); at != std::string::npos; at = s.find(from, at + to.size())) s.replace(at, from.size(), to);
    return s;
  };
  // A global outside the whitelist (protocol 2 GLOBAL lines are newline-terminated, so lengths may change).
  write_bytes(f, replace_all(p2, "cnumpy\ndtype\n", "cos\nsystem\n"));
  expect_error(open, f.string(), "global 'os.system' is not allowed");
  write_bytes(f, replace_all(p2, "c_codecs\nencode\n", "cbuiltins\neval\n"));
  expect_error(open, f.string(), "global 'builtins.eval' is not allowed");
  // Array bytes pickled as text for _codecs.encode(..., 'latin1'): U+00F8 (the 0xF8 of 1.5's float64)
  // made U+0138, which latin-1 cannot encode; it was once cut to the byte 0x38.
  write_bytes(f, replace_all(p2, "\xc3\xb8?", "\xc4\xb8?"));
  expect_error(open, f.string(), "a character beyond latin-1");
  // Truncated.
  write_bytes(f, p2.substr(0, p2.size() / 2));
  expect_error(open, f.string(), "truncated");
  // A missing key (same-length rename of every cam_intrinsic).
  write_bytes(f, replace_all(p2, "cam_intrinsic", "cam_intrinsiX"));
  expect_error(open, f.string(), "[0].cams.CAM_F0.cam_intrinsic: required key is missing");
  // A wrong dtype: every float64 array claims float32, so its bytes no longer match its shape.
  write_bytes(f, replace_all(p2, std::string("X\x02\x00\x00\x00" "f8", 7), std::string("X\x02\x00\x00\x00" "f4", 7)));
  expect_error(open, f.string(), "[0].ego2global: numpy data has 128 bytes, but 16 elements of f4 need 64");
  // A wrong type: timestamp as a string ('timestamp' key followed by LONG1 -> a BINUNICODE).
  const std::string ts_key = std::string("X\x09\x00\x00\x00timestamp", 14);
  const size_t at = p2.find(ts_key);
  ASSERT_NE(at, std::string::npos);
  std::string bad = p2;
  const size_t value = at + ts_key.size() + 2;  // after the BINPUT
  ASSERT_EQ(bad[value], '\x8a');                // LONG1 <n=7> <7 bytes>
  bad.replace(value, 9, std::string("X\x04\x00\x00\x00soon", 9));
  write_bytes(f, bad);
  expect_error(open, f.string(), "[0].timestamp: expected an integer, got str");
}

TEST(DataOpenScene, NumpyArraysOfARealMmdetPickle) {
  // The closest real analogue of an OpenScene pickle: mmdet3d's nuScenes infos (protocol 2) for the
  // nuScenes fixture's keyframe. Its numpy arrays must match the nuScenes reader's own chain.
  TRIG_REQUIRE_SHARED(root, kNuScenesFixture);
  const fs::path pkl = root / "nuscenes_infos_test.pkl";
  const auto value = read_numpy_pickle(pkl);
  const auto& info = value.find("infos")->as_list().at(0);
  const auto scene = open_nuscenes(reader("nuscenes", root, {{"allow_trimmed_tables", "true"}})).at(0);
  for (size_t c = 0; c < 6; ++c) {
    const auto& cam = scene->info().cameras[c];
    const auto& entry = *info.find("cams")->find(cam.name);
    const Eigen::MatrixXd K = to_matrix(*entry.find("cam_intrinsic"), pkl.string(), "cam_intrinsic", 3, 3);
    EXPECT_LT((K - cam.K).cwiseAbs().maxCoeff(), 1e-12) << cam.name;
    // mmdet3d's sensor2lidar includes both ego poses, like cam_from_lidar.
    Eigen::Matrix4d lidar_from_cam = Eigen::Matrix4d::Identity();
    lidar_from_cam.topLeftCorner<3, 3>() = to_matrix(*entry.find("sensor2lidar_rotation"), pkl.string(), "R", 3, 3);
    lidar_from_cam.topRightCorner<3, 1>() = to_matrix(*entry.find("sensor2lidar_translation"), pkl.string(), "t", 3, 1);
    EXPECT_LT((lidar_from_cam * scene->cam_from_lidar(0, c) - Eigen::Matrix4d::Identity()).cwiseAbs().maxCoeff(), 1e-6)
        << cam.name;
  }
  // numpy scalars (numpy.core.multiarray.scalar) in mmdet3d's newer info format.
  TRIG_REQUIRE_SHARED(mm, "fixtures/nuscenes/mmdetection3d/tests/data/nuscenes");
  const auto nus = read_numpy_pickle(mm / "nus_info.pkl");
  const auto& inst = nus.find("data_list")->as_list().at(0).find("instances")->as_list().at(0);
  const auto n = to_numpy_array(*inst.find("num_lidar_pts"), "nus_info.pkl", "num_lidar_pts");
  EXPECT_EQ(n.dtype, "i8");
  EXPECT_EQ(n.values, (std::vector<double>{169}));
}

// ================================================================================================
// Throughput on the fixtures (not a test: run with --gtest_also_run_disabled_tests
// --gtest_filter='*ViewsPerSecond*'). Per view: decode (+ undistort) + LiDAR/depth GT + resize to
// the 518-wide model input; loader threads 1 and 2, one intra-op thread each.
// ================================================================================================

struct BenchView {
  ScenePtr scene;
  size_t frame, camera;
};

double views_per_second(const std::vector<BenchView>& views, int threads, int passes, int64_t height) {
  ResizeOptions resize;
  resize.height = height;
  const auto one = [&](const BenchView& v) { return v.scene->model_view(v.frame, v.camera, resize).image.size(2); };
  for (const auto& v : views) one(v);  // warm-up (file cache, remap tables)
  const auto start = std::chrono::steady_clock::now();
  std::atomic<size_t> next{0};
  const size_t total = views.size() * static_cast<size_t>(passes);
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) {
    pool.emplace_back([&] {
      for (size_t i = next++; i < total; i = next++) one(views[i % views.size()]);
    });
  }
  for (auto& t : pool) t.join();
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return static_cast<double>(total) / s;
}

void report(const std::string& name, const std::vector<BenchView>& views, int64_t height) {
  {
    // Per-stage cost on one thread (ms per view), for the record.
    ResizeOptions resize;
    resize.height = height;
    double t_image = 0, t_depth = 0, t_resize = 0;
    for (const auto& v : views) {
      const auto a = std::chrono::steady_clock::now();
      const auto img = v.scene->image(v.frame, v.camera);
      const auto b = std::chrono::steady_clock::now();
      const auto d = v.scene->depth(v.frame, v.camera);
      const auto c = std::chrono::steady_clock::now();
      to_model_input(img, d, v.scene->info().cameras[v.camera].K, resize);
      const auto e = std::chrono::steady_clock::now();
      t_image += std::chrono::duration<double, std::milli>(b - a).count();
      t_depth += std::chrono::duration<double, std::milli>(c - b).count();
      t_resize += std::chrono::duration<double, std::milli>(e - c).count();
    }
    double t_fast = 0;
    for (const auto& v : views) {
      const auto a = std::chrono::steady_clock::now();
      v.scene->model_view(v.frame, v.camera, resize);
      t_fast += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - a).count();
    }
    const double n = static_cast<double>(views.size());
    std::cout << "[bench] " << name << ": reference path ms/view: image " << t_image / n << ", depth " << t_depth / n
              << ", resize " << t_resize / n << " (total " << (t_image + t_depth + t_resize) / n
              << "); model_view ms/view: " << t_fast / n << "\n";
  }
  for (int threads : {1, 2}) {
    const double vps = views_per_second(views, threads, 6, height);
    std::cout << "[bench] " << name << ": " << views.size() << " views, " << threads << " loader thread(s): " << vps
              << " views/s\n";
  }
}

// Official depth PNGs of KITTI: frames 5..85 with stand-in OXTS records (the fixture has none
// there), assembled in `dir` from links into the fixture.
std::shared_ptr<KittiScene> kitti_official_depth_scene(const fs::path& raw, const fs::path& depth_root, const ScratchDir& dir) {
  const fs::path src = raw / "2011_09_26", dst = dir / "2011_09_26";
  fs::create_directories(dst / kKittiDrive / "oxts/data");
  for (const char* f : {"calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"}) fs::create_symlink(src / f, dst / f);
  for (const char* d : {"image_02", "image_03", "velodyne_points"}) fs::create_directory_symlink(src / kKittiDrive / d, dst / kKittiDrive / d);
  for (int f : {0, 5, 25, 45, 65, 85}) {
    fs::copy_file(src / kKittiDrive / "oxts/data" / frame_name(std::min(f, 4), "txt"), dst / kKittiDrive / "oxts/data" / frame_name(f, "txt"));
  }
  return open_kitti(reader("kitti", dir.path(), {{"frames", "5,25,45,65,85"}, {"depth_root", depth_root.string()}})).at(0);
}

// OpenScene has no real sensor data here: 1920x1080 JPEGs of smooth noise, a binary .pcd of
// `points` points per frame, and the distorted variant of the synthetic pickle (so undistortion runs).
std::shared_ptr<OpenSceneScene> openscene_textured(const fs::path& os_dir, const ScratchDir& tmp, int points) {
  int replaced = 0;
  write_bytes(tmp / "log.pkl", with_distortion(test::read_bytes(os_dir / "openscene_like_protocol5.pkl"), &replaced));
  const auto scene = open_openscene(openscene_fixture(tmp / "log.pkl", tmp / "blobs")).at(0);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(7);
  const auto texture = at::upsample_bilinear2d(at::rand({1, 3, 68, 120}, gen), {1080, 1920}, false).squeeze(0);
  std::vector<std::array<float, 4>> pts;
  for (int k = 0; k < points; ++k) {
    const double a = k * 2.399963, r = 3 + (k % 997) * 0.08;
    pts.push_back({static_cast<float>(r * std::cos(a)), static_cast<float>(-1.5 + (k % 32) * 0.1), static_cast<float>(r * std::sin(a)), 1.f});
  }
  for (size_t t = 0; t < 2; ++t) {
    fs::create_directories(scene->lidar_path(t).parent_path());
    write_bytes(scene->lidar_path(t), pcd_header("binary", static_cast<int64_t>(pts.size())) + pcd_binary_records(pts));
    for (size_t c = 0; c < 8; ++c) {
      fs::create_directories(scene->image_path(t, c).parent_path());
      io::write_image(scene->image_path(t, c), texture);
    }
  }
  return scene;
}

// ================================================================================================
// The fast path (Scene::model_view) against to_model_input(image(), depth(), K) on every real
// fixture: pixels within the bound, K and depth identical (tests/support/model_view_check.h).
// ================================================================================================

TEST(ModelView, NuScenesKeyframeStaysWithinThePixelBound) {
  TRIG_REQUIRE_SHARED(nus, kNuScenesFixture);
  const auto scene = open_nuscenes(reader("nuscenes", nus, {{"allow_trimmed_tables", "true"}})).at(0);
  EXPECT_EQ(io::jpeg_scale_denominator(1600, 900, 518, 294), 2);
  ResizeOptions o;
  for (size_t c = 0; c < 6; ++c) test::expect_model_view_matches_reference(*scene, 0, c, o, "nuscenes " + scene->info().cameras[c].name);
}

TEST(ModelView, KittiVelodyneAndOfficialDepthStayWithinThePixelBound) {
  TRIG_REQUIRE_SHARED(raw, kKittiRaw);
  TRIG_REQUIRE_SHARED(depth_root, kKittiDepth);
  ResizeOptions o;
  o.height = 154;
  const auto scene = open_kitti(reader("kitti", raw, {{"frames", "0,1,2,3,4"}})).at(0);
  for (size_t c = 0; c < 2; ++c) test::expect_model_view_matches_reference(*scene, 2, c, o, "kitti velodyne camera " + std::to_string(c));
  ScratchDir dir;
  const auto gt = kitti_official_depth_scene(raw, depth_root, dir);
  ASSERT_TRUE(gt->has_official_depth(1, 0));
  for (size_t c = 0; c < 2; ++c) test::expect_model_view_matches_reference(*gt, 1, c, o, "kitti official depth camera " + std::to_string(c));
}

TEST(ModelView, OpenSceneUndistortedStaysWithinThePixelBound) {
  TRIG_REQUIRE_SHARED(os_dir, kOpenSceneFixture);
  ScratchDir tmp;
  const auto scene = openscene_textured(os_dir, tmp, 20000);
  ResizeOptions o;
  for (size_t c : {0u, 3u}) test::expect_model_view_matches_reference(*scene, 1, c, o, "openscene camera " + std::to_string(c));
}

TEST(DataReadersBench, DISABLED_ViewsPerSecond) {
  TRIG_REQUIRE_SHARED(nus, kNuScenesFixture);
  TRIG_REQUIRE_SHARED(raw, kKittiRaw);
  TRIG_REQUIRE_SHARED(depth_root, kKittiDepth);
  TRIG_REQUIRE_SHARED(os_dir, kOpenSceneFixture);
  const int intra = at::get_num_threads();
  at::set_num_threads(1);
  {
    std::vector<BenchView> views;
    const auto scene = open_nuscenes(reader("nuscenes", nus, {{"allow_trimmed_tables", "true"}})).at(0);
    for (size_t c = 0; c < 6; ++c) views.push_back({scene, 0, c});
    report("nuscenes (1600x900 JPEG + LIDAR_TOP 34.7k pts)", views, 294);
  }
  {
    std::vector<BenchView> views;
    const auto scene = open_kitti(reader("kitti", raw, {{"frames", "0,1,2,3,4"}})).at(0);
    for (size_t t = 0; t < 5; ++t)
      for (size_t c = 0; c < 2; ++c) views.push_back({scene, t, c});
    report("kitti velodyne (1242x375 PNG + 120k pts)", views, 154);
    ScratchDir dir;
    const auto gt = kitti_official_depth_scene(raw, depth_root, dir);
    std::vector<BenchView> gt_views;
    for (size_t t = 0; t < 5; ++t)
      for (size_t c = 0; c < 2; ++c) gt_views.push_back({gt, t, c});
    report("kitti official depth (1242x375 PNG + 16-bit GT PNG)", gt_views, 154);
  }
  {
    ScratchDir tmp;
    const auto scene = openscene_textured(os_dir, tmp, 150000);
    std::vector<BenchView> views;
    for (size_t t = 0; t < 2; ++t)
      for (size_t c = 0; c < 8; ++c) views.push_back({scene, t, c});
    report("openscene synthetic (1920x1080 JPEG + undistort + 150k-pt .pcd)", views, 294);
  }
  at::set_num_threads(intra);
}
}  // namespace
}  // namespace trig::data
