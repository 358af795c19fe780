#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <memory>

#include "tests/support/shared_data.h"
#include "trig/core/config.h"
#include "trig/data/prepared.h"
#include "trig/data/synth.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/transform.h"

namespace trig::data {
namespace {

constexpr double kPi = 3.14159265358979323846;

CameraInfo test_camera(int64_t w, int64_t h, double f) {
  CameraInfo cam;
  cam.name = "TEST";
  cam.width = w;
  cam.height = h;
  cam.K << f, 0, 0.5 * w, 0, f, 0.5 * h, 0, 0, 1;
  return cam;
}

// world_from_cam of a camera at `position` looking along world +x, pitched down by `pitch` radians.
Eigen::Matrix4d camera_looking_x(const Eigen::Vector3d& position, double pitch) {
  // Level: camera x = −world y, camera y = −world z, camera z = world x.
  Eigen::Matrix3d level;
  level << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  // Pitch down: rotate about the camera x axis so that z tilts towards +y (down).
  const Eigen::Matrix3d tilt = Eigen::AngleAxisd(-pitch, Eigen::Vector3d::UnitX()).toRotationMatrix();
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 3>(0, 0) = level * tilt;
  m.block<3, 1>(0, 3) = position;
  return m;
}

SynthOptions small_options() {
  SynthOptions o;
  o.scenes = 1;
  o.frames = 3;
  o.width = 128;
  o.height = 72;
  o.seed = 3;
  return o;
}

std::map<std::string, std::string> read_tree(const std::filesystem::path& root) {
  std::map<std::string, std::string> files;
  for (const auto& e : std::filesystem::recursive_directory_iterator(root)) {
    if (e.is_regular_file()) files[std::filesystem::relative(e.path(), root).string()] = test::read_bytes(e.path());
  }
  return files;
}

at::Tensor k_tensor(const Eigen::Matrix3d& k) {
  return at::tensor({k(0, 0), k(0, 1), k(0, 2), k(1, 0), k(1, 1), k(1, 2), k(2, 0), k(2, 1), k(2, 2)}, at::kDouble).view({3, 3});
}

}  // namespace

TEST(SynthRender, GroundPlaneDepthIsAnalytic) {
  SynthWorld world;  // no road, no objects: the ground plane only
  world.build();
  const double f = 80, h = 1.6;
  const auto cam = test_camera(96, 64, f);
  RenderOptions ro;
  ro.max_depth = 200;
  // Level camera: depth of row v below the horizon = h·fy/(v − cy); the horizon and above are sky (0).
  const auto level = render_view(world, cam, camera_looking_x({3, -2, h}, 0.0), ro);
  ASSERT_EQ(level.depth.sizes(), (at::IntArrayRef{64, 96}));
  ASSERT_EQ(level.image.sizes(), (at::IntArrayRef{3, 64, 96}));
  ASSERT_EQ(level.image.scalar_type(), at::kByte);
  const auto d = level.depth.accessor<float, 2>();
  int checked = 0;
  for (int64_t v = 0; v < 64; ++v) {
    for (int64_t u = 0; u < 96; u += 5) {
      const double expected = v > 32 ? h * f / (static_cast<double>(v) - 32.0) : 0.0;
      if (expected > ro.max_depth) continue;
      ASSERT_NEAR(d[v][u], expected, 1e-5 * std::max(1.0, expected)) << "u=" << u << " v=" << v;
      ++checked;
    }
  }
  EXPECT_GT(checked, 500);
  // Pitched down by 20°: z = h / (sin θ + cos θ·(v − cy)/fy) where the denominator is positive.
  const double theta = 20 * kPi / 180;
  const auto pitched = render_view(world, cam, camera_looking_x({0, 0, h}, theta), ro);
  const auto p = pitched.depth.accessor<float, 2>();
  int valid = 0;
  for (int64_t v = 0; v < 64; ++v) {
    const double denom = std::sin(theta) + std::cos(theta) * (static_cast<double>(v) - 32.0) / f;
    const double expected = denom > 0 && h / denom <= ro.max_depth ? h / denom : 0.0;
    for (int64_t u = 0; u < 96; u += 7) {
      ASSERT_NEAR(p[v][u], expected, 1e-5 * std::max(1.0, expected)) << "u=" << u << " v=" << v;
      valid += expected > 0;
    }
  }
  EXPECT_GT(valid, 500);
}

TEST(SynthRender, BoxAndCylinderDepthIsAnalytic) {
  SynthWorld world;
  SynthBox wall;  // a wall facing the camera: its face at x = 12
  wall.center = {13, 0};
  wall.half_length = 1;
  wall.half_width = 4;
  wall.height = 6;
  world.boxes.push_back(wall);
  SynthCylinder pole;  // a pole left of the wall, nearer: axis at x = 7, y = 5
  pole.center = {7, 5};
  pole.radius = 0.5;
  pole.height = 5;
  world.cylinders.push_back(pole);
  world.build();
  const double f = 100;
  const auto cam = test_camera(160, 100, f);
  const auto view = render_view(world, cam, camera_looking_x({0, 0, 1.5}, 0.0));
  const auto d = view.depth.accessor<float, 2>();
  // Wall: every pixel whose ray meets y in [−4, 4], z in [0, 6] at x = 12 has depth exactly 12.
  int on_wall = 0;
  for (int64_t v = 0; v < 100; ++v) {
    for (int64_t u = 0; u < 160; ++u) {
      const double y = -(u - 80.0) / f * 12, z = 1.5 - (v - 50.0) / f * 12;
      if (std::abs(y) < 3.9 && z > 0.1 && z < 5.9) {
        ASSERT_NEAR(d[v][u], 12.0, 1e-5) << "u=" << u << " v=" << v;
        ++on_wall;
      }
    }
  }
  EXPECT_GT(on_wall, 3000);
  // Pole: the ray through the axis (u where y/x = 5/7) meets the surface at camera z = 7·(1 − r/√(7²+5²)).
  const double u_axis = 80.0 - f * 5.0 / 7.0;  // not an integer: check the nearest column numerically
  const auto u0 = static_cast<int64_t>(std::lround(u_axis));
  const double xc = (static_cast<double>(u0) - 80.0) / f;  // camera x of the ray per unit z; world y = −xc·z
  // Solve |(z, −xc·z) − (7, 5)| = r for the nearer root.
  const double a = 1 + xc * xc, b = -2 * (7 - xc * 5), c = 49 + 25 - 0.25;
  const double z_pole = (-b - std::sqrt(b * b - 4 * a * c)) / (2 * a);
  EXPECT_NEAR(d[50][u0], z_pole, 1e-5);
  EXPECT_LT(d[50][u0], 12.0);
  // Up and to the right of the wall: sky.
  EXPECT_EQ(d[0][159], 0.f);
}

TEST(SynthRender, ThreadCountDoesNotChangePixels) {
  auto opt = small_options();
  const auto scene = generate_scene(opt, 0);
  RenderOptions one, three;
  one.threads = 1;
  three.threads = 3;
  for (int64_t c : {0, 3}) {
    const auto& cam = scene.info.cameras[static_cast<size_t>(c)];
    const Eigen::Matrix4d pose = scene.info.frames[1].world_from_ego * cam.ego_from_cam;
    const auto a = render_view(scene.world, cam, pose, one);
    const auto b = render_view(scene.world, cam, pose, three);
    EXPECT_TRUE(at::equal(a.image, b.image));
    EXPECT_TRUE(at::equal(a.depth, b.depth));
    // Not degenerate: textured, with valid depth on much of the image.
    EXPECT_GT(a.image.to(at::kFloat).std().item<double>(), 10.0);
    EXPECT_GT((a.depth > 0).sum().item<int64_t>(), 128 * 72 / 3);
  }
}

TEST(SynthRender, UnbuiltWorldIsAnError) {
  SynthWorld world;
  EXPECT_THROW(render_view(world, test_camera(8, 8, 8), Eigen::Matrix4d::Identity()), trig::Error);
}

TEST(SynthScene, RigPathAndSpeeds) {
  SynthOptions opt;
  opt.frames = 12;
  opt.width = 64;
  opt.height = 36;
  for (int64_t index : {0, 1, 2}) {
    const auto scene = generate_scene(opt, index);
    const auto& info = scene.info;
    ASSERT_EQ(info.cameras.size(), 6u);
    const std::vector<std::string> names{"CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT",
                                         "CAM_BACK", "CAM_BACK_RIGHT", "CAM_BACK_LEFT"};
    const std::vector<double> yaws{0, -55, 55, 180, -110, 110};
    for (size_t c = 0; c < 6; ++c) {
      const auto& cam = info.cameras[c];
      EXPECT_EQ(cam.name, names[c]);
      EXPECT_TRUE(geometry::is_rigid(cam.ego_from_cam, 1e-9));
      // Camera z (forward) within jitter of the nominal yaw, nearly level; camera y points down.
      const Eigen::Vector3d z = cam.ego_from_cam.block<3, 1>(0, 2), y = cam.ego_from_cam.block<3, 1>(0, 1);
      const double yaw = std::atan2(z.y(), z.x()) * 180 / kPi;
      double diff = std::remainder(yaw - yaws[c], 360.0);
      EXPECT_LT(std::abs(diff), 2.0) << cam.name;
      EXPECT_LT(std::abs(z.z()), 0.05);
      EXPECT_LT(y.z(), -0.99);
      EXPECT_NEAR(cam.ego_from_cam(2, 3), 1.5, 0.1);
      EXPECT_EQ(cam.width, 64);
      EXPECT_NEAR(cam.K(0, 0), 32 / std::tan(35 * kPi / 180), 1e-9);
      EXPECT_EQ(cam.K(0, 2), 32);
      EXPECT_EQ(cam.K(1, 2), 18);
    }
    ASSERT_EQ(info.frames.size(), 12u);
    for (size_t k = 0; k < info.frames.size(); ++k) {
      EXPECT_TRUE(geometry::is_rigid(info.frames[k].world_from_ego, 1e-9));
      EXPECT_EQ(info.frames[k].world_from_ego(2, 3), 0.0);
      EXPECT_GE(scene.speeds[k], 5.0);
      EXPECT_LE(scene.speeds[k], 15.0);
      if (k == 0) continue;
      EXPECT_EQ(info.frames[k].timestamp_us - info.frames[k - 1].timestamp_us, 500000);
      const Eigen::Vector3d step =
          info.frames[k].world_from_ego.block<3, 1>(0, 3) - info.frames[k - 1].world_from_ego.block<3, 1>(0, 3);
      EXPECT_GE(step.norm(), 0.999 * 5.0 * 0.5);
      EXPECT_LE(step.norm(), 15.0 * 0.5);
      // The ego moves forward along its own x axis (a smooth path, no skidding).
      const Eigen::Vector3d forward = info.frames[k - 1].world_from_ego.block<3, 1>(0, 0);
      EXPECT_GT(step.normalized().dot(forward), 0.99);
    }
    // The ego stays on its lane: every frame's position is on the road, right of the centre line.
    for (const auto& fr : info.frames) {
      double s = 0, d = 0;
      ASSERT_TRUE(scene.world.road_coordinates(fr.world_from_ego.block<2, 1>(0, 3), s, d));
      EXPECT_NEAR(d, scene.world.road.path_offset, 0.01);
      EXPECT_LT(d, 0);
    }
    EXPECT_GT(scene.world.boxes.size(), 20u);
    EXPECT_GT(scene.world.cylinders.size(), 5u);
  }
  // Other rig sizes: spread clockwise from the front.
  opt.cameras = 4;
  const auto rig = synth_rig(opt);
  ASSERT_EQ(rig.size(), 4u);
  for (size_t c = 0; c < 4; ++c) {
    const Eigen::Vector3d z = rig[c].ego_from_cam.block<3, 1>(0, 2);
    EXPECT_NEAR(std::remainder(std::atan2(z.y(), z.x()) * 180 / kPi + 90.0 * c, 360.0), 0.0, 1e-9);
  }
  EXPECT_EQ(rig[0].name, "CAM_00");
}

TEST(SynthScene, OptionsFromYaml) {
  const auto config = Config::from_string("synth:\n  frames: 4\n  seed: 7\n  image_format: jpg\n", "synth.yaml");
  const auto opt = read_options<SynthOptions>(config, "synth");
  EXPECT_EQ(opt.frames, 4);
  EXPECT_EQ(opt.seed, 7);
  EXPECT_EQ(opt.image_format, "jpg");
  EXPECT_EQ(opt.cameras, 6);
  test::expect_error([] { read_options<SynthOptions>(Config::from_string("synth:\n  frame: 4\n", "synth.yaml"), "synth"); },
                     "synth.yaml", "frames");
  test::expect_error([] { read_options<SynthOptions>(Config::from_string("synth:\n  max_depth: 400\n", "synth.yaml"), "synth"); },
                     "synth.yaml", "max_depth");
}

TEST(SynthScene, BadOptionsAreErrors) {
  SynthOptions opt;
  opt.max_depth = 300;
  test::expect_error([&] { opt.check(); }, "", "max_depth");
  opt = SynthOptions{};
  opt.image_format = "bmp";
  test::expect_error([&] { opt.check(); }, "", "image_format");
  opt = SynthOptions{};
  opt.min_speed = 20;
  test::expect_error([&] { generate_scene(opt, 0); }, "", "min_speed");
}

// Scenes written once for the file-level tests.
class SynthWritten : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = std::make_unique<test::ScratchDir>();
    paths_ = write_synthetic_scenes(dir_->path() / "a", small_options(), 2);
  }
  static void TearDownTestSuite() { dir_.reset(); }
  static std::unique_ptr<test::ScratchDir> dir_;
  static std::vector<std::filesystem::path> paths_;
};
std::unique_ptr<test::ScratchDir> SynthWritten::dir_;
std::vector<std::filesystem::path> SynthWritten::paths_;

TEST_F(SynthWritten, ReadsBackAsPreparedScene) {
  ASSERT_EQ(paths_.size(), 1u);
  const auto opt = small_options();
  EXPECT_EQ(paths_[0].filename().string(), synth_scene_name(opt, 0));
  const auto info = read_scene_json(paths_[0] / "scene.json");
  const auto scene = PreparedScene::open(paths_[0]);
  EXPECT_EQ(scene->info().dataset, "synthetic");
  ASSERT_EQ(info.cameras.size(), 6u);
  EXPECT_EQ(info.cameras[0].name, "CAM_FRONT");
  ASSERT_EQ(info.frames.size(), 3u);
  const auto generated = generate_scene(opt, 0);
  for (size_t c = 0; c < 6; ++c) {
    EXPECT_EQ(info.cameras[c].name, generated.info.cameras[c].name);
    EXPECT_TRUE(info.cameras[c].K.isApprox(generated.info.cameras[c].K, 1e-12));
    EXPECT_TRUE(info.cameras[c].ego_from_cam.isApprox(generated.info.cameras[c].ego_from_cam, 1e-12));
  }
  const auto views = render_frame(generated, 1);
  for (size_t c = 0; c < 6; ++c) {
    EXPECT_TRUE(info.frames[1].world_from_ego.isApprox(generated.info.frames[1].world_from_ego, 1e-12));
    EXPECT_EQ(info.frames[1].timestamp_us, generated.info.frames[1].timestamp_us);
    const auto image = scene->image(1, c);
    ASSERT_EQ(image.sizes(), (at::IntArrayRef{3, 72, 128}));
    // PNG is lossless: the stored bytes are the rendered ones.
    EXPECT_TRUE(at::equal(at::round(image * 255).to(at::kByte), views[c].image));
    const auto depth = scene->depth(1, c);
    ASSERT_TRUE(depth.defined());
    ASSERT_EQ(depth.sizes(), (at::IntArrayRef{72, 128}));
    // 16-bit PNG of metres × 256: within half a step, zeros kept.
    EXPECT_LE((depth - views[c].depth).abs().max().item<double>(), 0.5 / 256 + 1e-6);
    EXPECT_TRUE(at::equal(depth == 0, views[c].depth == 0));
    EXPECT_LE(depth.max().item<double>(), opt.max_depth);
  }
}

TEST_F(SynthWritten, DeterministicAcrossRunsAndThreadsSeedDependent) {
  const auto a = read_tree(dir_->path() / "a");
  test::ScratchDir other;
  write_synthetic_scenes(other.path() / "b", small_options(), 1);  // one thread instead of two
  const auto b = read_tree(other.path() / "b");
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(a.size(), 1u + 2u * 6u * 3u);  // scene.json + images + depth
  for (const auto& [name, bytes] : a) {
    ASSERT_TRUE(b.count(name)) << name;
    EXPECT_TRUE(bytes == b.at(name)) << name << " differs between runs";
  }
  auto opt = small_options();
  opt.seed = 4;
  write_synthetic_scenes(other.path() / "c", opt, 2);
  const auto c = read_tree(other.path() / "c" / synth_scene_name(opt, 0));
  const auto a0 = read_tree(paths_[0]);
  ASSERT_EQ(c.size(), a0.size());
  int same = 0;
  for (const auto& [name, bytes] : a0) same += c.count(name) && c.at(name) == bytes;
  EXPECT_EQ(same, 0) << "a different seed should change every file";
}

// Depth of view (t,c) unprojected with the written K and poses lands where another view sees the same
// surface: projected camera z within the depth of the 2×2 pixel neighbourhood (± max(5 cm, 1%)).
TEST_F(SynthWritten, MultiViewDepthIsConsistent) {
  const auto scene = PreparedScene::open(paths_[0]);
  const auto& info = scene->info();
  auto world_from_cam = [&](size_t t, size_t c) {
    return geometry::to_tensor(info.frames[t].world_from_ego * info.cameras[c].ego_from_cam);
  };
  struct Counts {
    int64_t agree = 0, closer = 0, occluded = 0;
  };
  auto compare = [&](size_t ts, size_t cs, size_t tt, size_t ct, const Eigen::Vector3d& shift) {
    const auto depth_s = scene->depth(ts, cs).to(at::kDouble);
    const auto depth_t = scene->depth(tt, ct).to(at::kDouble);
    const auto ks = k_tensor(info.cameras[cs].K), kt = k_tensor(info.cameras[ct].K);
    auto src = world_from_cam(ts, cs);
    src.select(1, 3).narrow(0, 0, 3) += at::tensor({shift.x(), shift.y(), shift.z()}, at::kDouble);
    const auto tgt_from_src = at::matmul(geometry::invert_rigid(world_from_cam(tt, ct)), src);
    const auto pts = geometry::points_in_cam_from_depth(depth_s, ks).reshape({-1, 3});
    const auto in_t = geometry::transform_points(tgt_from_src, pts);
    const auto uv = geometry::project_points(kt, in_t);
    const auto ds = depth_s.reshape({-1});
    const auto dt = depth_t.accessor<double, 2>();
    const auto p = in_t.accessor<double, 2>();
    const auto q = uv.accessor<double, 2>();
    const auto valid = ds.accessor<double, 1>();
    const int64_t w = depth_t.size(1), h = depth_t.size(0);
    Counts n;
    for (int64_t i = 0; i < ds.size(0); ++i) {
      if (valid[i] <= 0 || p[i][2] <= 0.5) continue;
      const double u = q[i][0], v = q[i][1];
      if (!(u >= 0 && v >= 0 && u < w - 1 && v < h - 1)) continue;
      const auto u0 = static_cast<int64_t>(u), v0 = static_cast<int64_t>(v);
      double lo = 1e9, hi = 0;
      bool holes = false;
      for (int64_t dv = 0; dv < 2; ++dv) {
        for (int64_t du = 0; du < 2; ++du) {
          const double d = dt[v0 + dv][u0 + du];
          holes |= d <= 0;
          lo = std::min(lo, d), hi = std::max(hi, d);
        }
      }
      if (holes) continue;
      const double z = p[i][2], tol = std::max(0.05, 0.01 * z);
      if (z < lo - tol) {
        ++n.closer;  // the target sees through this point: inconsistent
      } else if (z > hi + tol) {
        ++n.occluded;  // something nearer hides it in the target view
      } else {
        ++n.agree;
      }
    }
    return n;
  };
  const int64_t pixels = 128 * 72;
  // Same camera, next frame; neighbouring cameras of one frame (55° apart, 70° field of view); the
  // front camera of frame 0 seen by the front-left camera of frame 2.
  const std::vector<std::array<size_t, 4>> pairs{{0, 0, 1, 0}, {1, 3, 2, 3}, {0, 0, 0, 1}, {1, 2, 1, 0}, {0, 0, 2, 2}};
  for (const auto& [ts, cs, tt, ct] : pairs) {
    const auto n = compare(ts, cs, tt, ct, Eigen::Vector3d::Zero());
    const double ratio = static_cast<double>(n.agree) / std::max<int64_t>(1, n.agree + n.closer);
    SCOPED_TRACE(testing::Message() << "(t" << ts << ",c" << cs << ") -> (t" << tt << ",c" << ct << "): agree "
                                    << n.agree << " closer " << n.closer << " occluded " << n.occluded);
    EXPECT_GT(n.agree, pixels / 20);
    EXPECT_GT(ratio, 0.95);
  }
  // The check can fail: a 0.5 m error in the source pose (height) breaks the agreement.
  const auto bad = compare(0, 0, 1, 0, Eigen::Vector3d(0.0, 0.0, 0.5));
  EXPECT_LT(static_cast<double>(bad.agree) / std::max<int64_t>(1, bad.agree + bad.closer), 0.8);
}

TEST(SynthContactSheet, LayoutAndDownscale) {
  const auto scene = generate_scene(small_options(), 0);
  const auto views = render_frame(scene, 0);
  const auto full = contact_sheet(views, 150, 100000);
  ASSERT_EQ(full.sizes(), (at::IntArrayRef{3, 144, 6 * 128}));
  EXPECT_TRUE(at::equal(full.narrow(1, 0, 72).narrow(2, 128, 128), views[1].image));
  // Depth row: black exactly where depth is 0.
  const auto depth_row = full.narrow(1, 72, 72).narrow(2, 0, 128);
  EXPECT_TRUE(at::equal(depth_row.sum(0) == 0, views[0].depth == 0));
  const auto small = contact_sheet(views, 150, 400);
  EXPECT_EQ(small.size(2), 6 * 128 / 2);
  EXPECT_EQ(small.size(1), 72);
}

}  // namespace trig::data
