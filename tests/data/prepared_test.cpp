#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <fstream>
#include <sstream>

#include "tests/support/shared_data.h"
#include "trig/data/prepared.h"
#include "trig/data/rig_folder.h"
#include "trig/data/sampler.h"
#include "trig/geometry/transform.h"
#include "trig/io/image.h"

namespace trig::data {
namespace {

using test::expect_error;
using test::ScratchDir;

SceneInfo two_camera_info() {
  SceneInfo info;
  info.dataset = "unit";
  info.scene = "scene-0001";
  for (int c = 0; c < 2; ++c) {
    CameraInfo cam;
    cam.name = c == 0 ? "CAM_FRONT" : "CAM_BACK";
    cam.width = 12;
    cam.height = 8;
    cam.K << 10, 0, 6, 0, 11, 4, 0, 0, 1;
    cam.ego_from_cam = geometry::rigid_from_quat_wxyz(Eigen::Vector4d(0.5, -0.5, 0.5, -0.5 + c), Eigen::Vector3d(1.5, 0, 1.6));
    info.cameras.push_back(cam);
  }
  return info;
}

// Writes a 3-frame scene with PNG images; returns the images and depths written.
void write_scene(const std::filesystem::path& dir, std::vector<at::Tensor>& images, std::vector<at::Tensor>& depths,
                 const std::string& format = "png") {
  PreparedSceneWriter writer(dir, two_camera_info(), {format});
  auto gen = at::make_generator<at::CPUGeneratorImpl>(3);
  for (int t = 0; t < 3; ++t) {
    std::vector<at::Tensor> im, de;
    for (int c = 0; c < 2; ++c) {
      im.push_back(at::randint(0, 256, {3, 8, 12}, gen, at::kByte));
      auto d = 1 + 80 * at::rand({8, 12}, gen);
      d[0][0] = 0;  // an invalid pixel
      de.push_back(d);
    }
    Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();
    pose(0, 3) = 5.0 * t;
    writer.add_frame(1000000 + 500000 * t, pose, im, de);
    images.insert(images.end(), im.begin(), im.end());
    depths.insert(depths.end(), de.begin(), de.end());
  }
  writer.finish();
}

nlohmann::json load_json(const std::filesystem::path& p) {
  std::ifstream in(p);
  return nlohmann::json::parse(in);
}
void save_json(const std::filesystem::path& p, const nlohmann::json& j) { std::ofstream(p) << j.dump(1); }

ReaderOptions reader(const std::string& type, const std::filesystem::path& root, int64_t max_scenes = 0) {
  ReaderOptions o;
  o.type = type;
  o.root = root.string();
  o.max_scenes = max_scenes;
  return o;
}

}  // namespace

TEST(Prepared, RoundTrip) {
  ScratchDir dir;
  std::vector<at::Tensor> images, depths;
  write_scene(dir.path(), images, depths);
  const auto scene = PreparedScene::open(dir.path());
  const auto& info = scene->info();
  const auto expected = two_camera_info();
  EXPECT_EQ(info.dataset, "unit");
  EXPECT_EQ(info.scene, "scene-0001");
  ASSERT_EQ(info.cameras.size(), 2u);
  ASSERT_EQ(info.frames.size(), 3u);
  for (int c = 0; c < 2; ++c) {
    EXPECT_EQ(info.cameras[c].name, expected.cameras[c].name);
    EXPECT_TRUE(info.cameras[c].K.isApprox(expected.cameras[c].K, 0));
    EXPECT_TRUE(info.cameras[c].ego_from_cam.isApprox(expected.cameras[c].ego_from_cam, 1e-15));
  }
  EXPECT_EQ(info.frames[2].timestamp_us, 2000000);
  EXPECT_DOUBLE_EQ(info.frames[2].world_from_ego(0, 3), 10.0);
  EXPECT_EQ(info.frames[1].images[1], "images/CAM_BACK/000001.png");
  for (int t = 0; t < 3; ++t) {
    for (int c = 0; c < 2; ++c) {
      const auto img = scene->image(t, c);
      EXPECT_TRUE(at::equal((img * 255).round().to(at::kByte), images[t * 2 + c])) << t << "," << c;
      const auto d = scene->depth(t, c);
      EXPECT_LE((d - depths[t * 2 + c]).abs().max().item<double>(), 0.5 / 256 + 1e-6);  // 1/256 m quantisation
      EXPECT_EQ(d[0][0].item<float>(), 0.f);
    }
  }
  // Writing the read info again gives the same scene.json, byte for byte.
  const auto original = test::read_bytes(dir / "scene.json");
  write_scene_json(dir / "again.json", info);
  EXPECT_EQ(test::read_bytes(dir / "again.json"), original);
}

TEST(Prepared, JpegImagesAndTheRegistry) {
  ScratchDir dir;
  std::vector<at::Tensor> images, depths;
  write_scene(dir / "a" / "s1", images, depths, "jpg");
  write_scene(dir / "b", images, depths, "png");
  const auto scenes = open_scenes(reader("prepared", dir.path()));
  ASSERT_EQ(scenes.size(), 2u);
  EXPECT_EQ(scenes[0]->info().frames[0].images[0], "images/CAM_FRONT/000000.jpg");
  EXPECT_EQ(scenes[0]->image(0, 0).sizes(), (at::IntArrayRef{3, 8, 12}));
  EXPECT_EQ(open_scenes(reader("prepared", dir.path(), 1)).size(), 1u);
  expect_error([&] { open_scenes(reader("prepard", dir.path())); }, "", "did you mean 'prepared'");
  expect_error([&] { open_scenes(reader("prepared", dir / "a" / "s1" / "images")); }, "images", "no prepared scenes");
}

TEST(Prepared, BadSceneJsonGivesClearErrors) {
  ScratchDir dir;
  std::vector<at::Tensor> images, depths;
  write_scene(dir.path(), images, depths);
  const auto path = dir / "scene.json";
  const auto good = load_json(path);
  const auto file = path.string();
  const auto check = [&](const std::function<void(nlohmann::json&)>& edit, const std::string& word) {
    auto j = good;
    edit(j);
    save_json(path, j);
    expect_error([&] { PreparedScene::open(dir.path()); }, "scene.json", word);
  };
  check([](auto& j) { j.erase("cameras"); }, "cameras: required key is missing");
  check([](auto& j) { j["format"] = "colmap"; }, "format");
  check([](auto& j) { j["version"] = 7; }, "unsupported version 7");
  check([](auto& j) { j["cameras"][1]["width"] = "wide"; }, "cameras[1].width: expected an integer");
  check([](auto& j) { j["cameras"][0]["K"][2][2] = 2.0; }, "cameras[0].K");
  check([](auto& j) { j["cameras"][0]["K"] = {{1, 0}, {0, 1}}; }, "3x3 matrix");
  check([](auto& j) { j["cameras"][1]["name"] = "CAM_FRONT"; }, "duplicate camera name");
  check([](auto& j) { j["cameras"][0]["ego_from_cam"][0][0] = 2.0; }, "cameras[0].ego_from_cam: is not a rigid transform");
  check([](auto& j) { j["frames"][1]["world_from_ego"][0][3] = "x"; }, "frames[1].world_from_ego");
  check([](auto& j) { j["frames"][2]["world_from_ego"][1][1] = -1.0; }, "frames[2].world_from_ego: is not a rigid");
  check([](auto& j) { j["frames"][0]["images"].erase(1); }, "frames[0].images: expected one file per camera (2), got 1");
  check([](auto& j) { j["frames"][0]["depth"] = {"depth/CAM_FRONT/000000.png"}; }, "frames[0].depth");
  check([](auto& j) { j["frames"][1]["timestamp_us"] = 0; }, "timestamps must increase");
  check([](auto& j) { j["frames"][1]["world_from_cam"] = {j["frames"][1]["world_from_ego"]}; },
        "frames[1].world_from_cam: expected one 4x4 pose per camera (2), got 1");
  check([](auto& j) { j["frames"][1]["world_from_cam"] = "poses"; }, "frames[1].world_from_cam: expected one 4x4 pose");
  check([](auto& j) {
    j["frames"][0]["world_from_cam"] = {j["frames"][0]["world_from_ego"], j["frames"][0]["world_from_ego"]};
    j["frames"][0]["world_from_cam"][1][2][2] = 3.0;
  }, "frames[0].world_from_cam[1]: is not a rigid transform");
  check([](auto& j) { j["frames"][0]["images"][0] = "images/missing.png"; }, "file not found");
  // Non-finite numbers: JSON has no NaN or infinity; a value that overflows a double is refused.
  {
    auto text = good.dump();
    const std::string key = "\"world_from_ego\":[[";
    const size_t at = text.find(key) + key.size();
    text.replace(at, text.find(',', at) - at, "1e999");
    test::write_bytes(path, text);
    expect_error([&] { PreparedScene::open(dir.path()); }, "scene.json", "number overflow");
  }
  // Truncated / not JSON / missing.
  test::write_bytes(path, good.dump().substr(0, 40));
  expect_error([&] { PreparedScene::open(dir.path()); }, "scene.json", "not valid JSON");
  std::filesystem::remove(path);
  expect_error([&] { PreparedScene::open(dir.path()); }, "scene.json", "not found");
  save_json(path, good);
  // Image of the wrong size, depth of the wrong type: errors at load, naming the file.
  io::write_image(dir / "images/CAM_BACK/000002.png", at::zeros({3, 5, 5}));
  const auto scene = PreparedScene::open(dir.path());
  expect_error([&] { scene->image(2, 1); }, "000002.png", "but scene.json declares 12x8");
  io::write_image(dir / "depth/CAM_FRONT/000001.png", at::zeros({8, 12}));
  expect_error([&] { scene->depth(1, 0); }, "depth/CAM_FRONT/000001.png", "16-bit");
}

namespace {
std::string matrix_yaml(const Eigen::MatrixXd& m) {
  std::ostringstream os;
  os.precision(17);
  os << "[";
  for (int i = 0; i < m.rows(); ++i) {
    os << (i ? ", [" : "[");
    for (int j = 0; j < m.cols(); ++j) os << (j ? ", " : "") << m(i, j);
    os << "]";
  }
  os << "]";
  return os.str();
}

// The cameras: section of a rig.yaml for the cameras of `info`.
std::string cameras_yaml(const SceneInfo& info) {
  std::string yaml = "cameras:\n";
  for (const auto& c : info.cameras)
    yaml += "  - {name: " + c.name + ", K: " + matrix_yaml(c.K) + ", ego_from_cam: " + matrix_yaml(c.ego_from_cam) + "}\n";
  return yaml;
}
}  // namespace

TEST(RigFolder, ImagesPlusRigYamlGiveTheSameScene) {
  ScratchDir dir;
  std::vector<at::Tensor> images, depths;
  write_scene(dir.path(), images, depths);
  const auto prepared = PreparedScene::open(dir.path());
  const auto& info = prepared->info();
  std::string yaml = "dataset: mine\nscene: drive\n" + cameras_yaml(info);
  test::write_bytes(dir / "rig.yaml", yaml);
  auto rig = open_rig_folder(dir.path());
  EXPECT_FALSE(rig.has_poses);
  const auto& r = rig.scene->info();
  ASSERT_EQ(r.cameras.size(), 2u);
  ASSERT_EQ(r.frames.size(), 3u);
  EXPECT_EQ(r.scene, "drive");
  EXPECT_EQ(r.cameras[1].width, 12);
  EXPECT_TRUE(r.cameras[1].K.isApprox(info.cameras[1].K, 1e-15));
  EXPECT_TRUE(r.cameras[0].ego_from_cam.isApprox(info.cameras[0].ego_from_cam, 1e-15));
  EXPECT_EQ(r.frames[1].timestamp_us, 500000);  // fps 2 by default
  EXPECT_TRUE(at::equal(rig.scene->image(2, 1), prepared->image(2, 1)));
  // With poses.
  yaml += "frames:\n";
  for (const auto& f : info.frames) {
    yaml += "  - {timestamp_us: " + std::to_string(f.timestamp_us) + ", world_from_ego: " + matrix_yaml(f.world_from_ego) + "}\n";
  }
  test::write_bytes(dir / "rig.yaml", yaml);
  rig = open_rig_folder(dir.path());
  EXPECT_TRUE(rig.has_poses);
  EXPECT_DOUBLE_EQ(rig.scene->info().frames[2].world_from_ego(0, 3), 10.0);
  // Strict: an unknown key, a bad matrix, a frame count that does not match the images.
  test::write_bytes(dir / "rig.yaml", yaml + "fsp: 3\n");
  expect_error([&] { open_rig_folder(dir.path()); }, "rig.yaml", "did you mean 'fps'");
  test::write_bytes(dir / "rig.yaml", "cameras:\n  - {name: CAM_FRONT, K: [[1, 0], [0, 1]], ego_from_cam: []}\n");
  expect_error([&] { open_rig_folder(dir.path()); }, "rig.yaml", "cameras[0].K: expected a 3x3 matrix");
  test::write_bytes(dir / "rig.yaml", yaml.substr(0, yaml.rfind("  - {timestamp_us")));
  expect_error([&] { open_rig_folder(dir.path()); }, "rig.yaml", "lists 2 frames but every camera folder holds 3");
}

// Cameras with unequal image counts: paired by the timestamps in their names (the back camera fires
// 30 ms after the front and missed one frame), else refused with one line naming every camera's count.
TEST(RigFolder, UnequalImageCountsArePairedByTimestampOrRefused) {
  ScratchDir dir;
  std::vector<at::Tensor> images, depths;
  write_scene(dir.path(), images, depths);
  const auto prepared = PreparedScene::open(dir.path());
  const auto& info = prepared->info();
  ScratchDir rig;
  test::write_bytes(rig / "rig.yaml", cameras_yaml(info));
  const std::string front = info.cameras[0].name, back = info.cameras[1].name;
  std::filesystem::create_directories(rig / "images" / front);
  std::filesystem::create_directories(rig / "images" / back);
  const auto img = at::rand({3, info.cameras[0].height, info.cameras[0].width});
  for (int64_t k = 0; k < 4; ++k) {
    const int64_t t = 1533151603000000 + k * 500000;
    io::write_image(rig / "images" / front / (std::to_string(t) + ".png"), img);
    if (k != 2) io::write_image(rig / "images" / back / (std::to_string(t + 30000) + ".png"), img * 0.5);
  }
  auto r = open_rig_folder(rig.path());
  const auto& frames = r.scene->info().frames;
  ASSERT_EQ(frames.size(), 3u);  // the frame the back camera missed is left out, not paired with a neighbour
  EXPECT_EQ(frames[2].images[0], "images/" + front + "/1533151604500000.png");
  EXPECT_EQ(frames[2].images[1], "images/" + back + "/1533151604530000.png");
  EXPECT_EQ(frames[1].images[1], "images/" + back + "/1533151603530000.png");
  // Names without a timestamp: refused, naming each camera's count.
  std::filesystem::rename(rig / "images" / back / "1533151603030000.png", rig / "images" / back / "first.png");
  expect_error([&] { open_rig_folder(rig.path()); }, "rig.yaml", front + ": 4, " + back + ": 3");
}

TEST(Prepared, WriterRejectsBadFrames) {
  ScratchDir dir;
  PreparedSceneWriter writer(dir.path(), two_camera_info());
  const Eigen::Matrix4d eye = Eigen::Matrix4d::Identity();
  expect_error([&] { writer.add_frame(0, eye, {at::zeros({3, 8, 12})}); }, "", "one image per camera (2), got 1");
  expect_error([&] { writer.add_frame(0, eye, {at::zeros({3, 8, 12}), at::zeros({3, 9, 12})}); }, "", "CAM_BACK expects");
  Eigen::Matrix4d bad = eye;
  bad(3, 3) = 2;
  expect_error([&] { writer.add_frame(0, bad, {at::zeros({3, 8, 12}), at::zeros({3, 8, 12})}); }, "", "not a rigid");
  expect_error([&] { PreparedSceneWriter(dir / "x", two_camera_info(), {"bmp"}); }, "", "jpg or png");
}

// Cameras that fire at different times (nuScenes): each view's own pose is written, read back, and is
// the pose every consumer gets (world_from_cam, the clip, cam_from_ref); frames without one compose.
TEST(Prepared, PerCameraPosesRoundTripAndAreTheViewsPose) {
  ScratchDir dir;
  const auto info = two_camera_info();
  PreparedSceneWriter writer(dir.path(), info);
  const std::vector<at::Tensor> im = {at::zeros({3, 8, 12}), at::zeros({3, 8, 12})};
  Eigen::Matrix4d w0 = Eigen::Matrix4d::Identity(), w1 = Eigen::Matrix4d::Identity();
  w1(0, 3) = 5;
  // Camera 1 exposed 40 ms after camera 0 at 10 m/s: its ego pose is 0.4 m further on.
  Eigen::Matrix4d w0_late = w0, w1_late = w1;
  w0_late(0, 3) += 0.4;
  w1_late(0, 3) += 0.4;
  const std::vector<Eigen::Matrix4d> views0 = {w0 * info.cameras[0].ego_from_cam, w0_late * info.cameras[1].ego_from_cam};
  const std::vector<Eigen::Matrix4d> views1 = {w1 * info.cameras[0].ego_from_cam, w1_late * info.cameras[1].ego_from_cam};
  writer.add_frame(0, w0, im, {}, views0);
  writer.add_frame(500000, w1, im, {}, views1);
  writer.add_frame(1000000, w1, im);  // no per-camera poses: composed
  expect_error([&] { writer.add_frame(2000000, w1, im, {}, {w1}); }, "", "one pose per camera (2) or none, got 1");
  writer.finish();
  const auto scene = PreparedScene::open(dir.path());
  const auto& read = scene->info();
  for (size_t c = 0; c < 2; ++c) {
    EXPECT_TRUE(world_from_cam(read, 0, c).isApprox(views0[c], 1e-15)) << c;
    EXPECT_TRUE(world_from_cam(read, 1, c).isApprox(views1[c], 1e-15)) << c;
    EXPECT_TRUE(world_from_cam(read, 2, c).isApprox(w1 * info.cameras[c].ego_from_cam, 1e-15)) << c;
  }
  EXPECT_GT((world_from_cam(read, 0, 1) - read.frames[0].world_from_ego * read.cameras[1].ego_from_cam).norm(), 0.39);
  ClipRef ref;
  ref.frames = {0, 1};
  ref.cameras = {0, 1};
  ResizeOptions resize;
  resize.width = 28;
  resize.height = 14;
  const auto clip = load_clip(*scene, ref, resize);
  ASSERT_TRUE(clip.world_from_cam.defined());
  EXPECT_TRUE(at::allclose(clip.world_from_cam[0][1], geometry::to_tensor(views0[1])));
  // cam_from_ref reads the views' own poses: camera 1 of frame 0 is 0.4 m ahead of the static rig.
  const auto rel = cam_from_ref(clip);
  const Eigen::Matrix4d expected = views0[1].inverse() * views0[0];
  EXPECT_TRUE(at::allclose(rel[0][1], geometry::to_tensor(expected), 0, 1e-12));
  Clip composed = clip;
  composed.world_from_cam = at::Tensor();
  EXPECT_GT((cam_from_ref(composed)[0][1] - rel[0][1]).abs().max().item<double>(), 0.1);
  // Writing the read info again keeps them, byte for byte.
  write_scene_json(dir / "again.json", read);
  EXPECT_EQ(test::read_bytes(dir / "again.json"), test::read_bytes(dir / "scene.json"));
}

TEST(Prepared, CamFromRefOfAClip) {
  Clip clip;
  const auto info = two_camera_info();
  clip.ego_from_cam = at::stack({geometry::to_tensor(info.cameras[0].ego_from_cam), geometry::to_tensor(info.cameras[1].ego_from_cam)});
  Eigen::Matrix4d w1 = Eigen::Matrix4d::Identity();
  w1(0, 3) = 5;
  clip.world_from_ego = at::stack({geometry::to_tensor(Eigen::Matrix4d::Identity()), geometry::to_tensor(w1)});
  clip.images = at::zeros({2, 2, 3, 4, 4});
  const auto ref = cam_from_ref(clip);
  EXPECT_TRUE(at::allclose(ref[0][0], at::eye(4, at::kDouble)));
  // The front camera one frame later sits 5 m further along the ego x axis: its centre in the
  // reference camera frame is ref_from_ego · (5, 0, 0) relative to the reference centre.
  const auto centre = geometry::translation_of(geometry::invert_rigid(ref[1][0]));
  const Eigen::Matrix4d cam_from_ego = geometry::invert_rigid(info.cameras[0].ego_from_cam);
  const Eigen::Vector3d expected = cam_from_ego.topLeftCorner<3, 3>() * Eigen::Vector3d(5, 0, 0);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(centre[i].item<double>(), expected[i], 1e-12);
}

}  // namespace trig::data
