#include <gtest/gtest.h>

#include "tests/support/shared_data.h"
#include "trig/geometry/transform.h"
#include "trig/io/colormap.h"
#include "trig/io/geometry_files.h"
#include "trig/io/stream_files.h"

namespace trig::io {
namespace {
using test::expect_error;
using test::ScratchDir;
}  // namespace

TEST(GeometryFiles, PlyRoundTripAndBadFiles) {
  ScratchDir dir;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(1);
  const auto pts = at::randn({257, 3}, gen);
  const auto col = at::randint(0, 256, {257, 3}, gen, at::kByte);
  write_ply(dir / "a.ply", pts, col);
  const auto back = read_ply(dir / "a.ply");
  EXPECT_TRUE(at::equal(back.points, pts));
  EXPECT_TRUE(at::equal(back.colors, col));
  const auto bytes = test::read_bytes(dir / "a.ply");
  test::write_bytes(dir / "cut.ply", bytes.substr(0, bytes.size() - 7));
  expect_error([&] { read_ply(dir / "cut.ply"); }, "cut.ply", "declares 257 vertices");
  // A count whose n · 15 wraps to the 14 bytes present (2^64 + 14 = 15 · 1229782938247303442).
  std::string wrap = bytes.substr(0, bytes.find("end_header\n") + 11) + std::string(14, '\0');
  const size_t at = wrap.find("vertex 257");
  ASSERT_NE(at, std::string::npos);
  wrap.replace(at, 10, "vertex 1229782938247303442");
  test::write_bytes(dir / "wrap.ply", wrap);
  expect_error([&] { read_ply(dir / "wrap.ply"); }, "wrap.ply", "declares 1229782938247303442 vertices");
  test::write_bytes(dir / "no.ply", "hello");
  expect_error([&] { read_ply(dir / "no.ply"); }, "no.ply", "not a PLY file");
  expect_error([&] { write_ply(dir / "x.ply", at::zeros({3, 2})); }, "x.ply", "expected [N,3]");
}

TEST(GeometryFiles, TumTrajectoryRoundTrip) {
  ScratchDir dir;
  std::vector<TimedPose> poses;
  for (int i = 0; i < 5; ++i) {
    poses.push_back({0.5 * i, geometry::rigid_from_quat_wxyz(Eigen::Vector4d(0.9, 0.1 * i, -0.2, 0.3),
                                                             Eigen::Vector3d(i, -2.0 * i, 0.25))});
  }
  write_tum_trajectory(dir / "t.tum", poses);
  const auto back = read_tum_trajectory(dir / "t.tum");
  ASSERT_EQ(back.size(), 5u);
  for (int i = 0; i < 5; ++i) {
    EXPECT_DOUBLE_EQ(back[i].timestamp_s, 0.5 * i);
    EXPECT_TRUE(back[i].world_from_cam.isApprox(poses[i].world_from_cam, 1e-12));
  }
  test::write_bytes(dir / "bad.tum", "0.0 1 2 3 0 0 0\n");
  expect_error([&] { read_tum_trajectory(dir / "bad.tum"); }, "bad.tum", "line 1: expected 8 numbers, got 7");
}

TEST(GeometryFiles, ColmapTextRoundTrip) {
  ScratchDir dir;
  ColmapModel m;
  m.cameras = {{1, 518, 294, 300.5, 301.25, 259, 147}, {2, 518, 294, 250, 250, 258.5, 146.5}};
  m.images = {{1, 1, "CAM_FRONT/000000.jpg", geometry::rigid_from_quat_wxyz(Eigen::Vector4d(1, 0, 0, 0), Eigen::Vector3d(0, 0, 0))},
              {2, 2, "CAM_BACK/000000.jpg",
               geometry::rigid_from_quat_wxyz(Eigen::Vector4d(0.2, 0.1, 0.9, -0.1), Eigen::Vector3d(1, 2, -3))}};
  m.points = at::tensor({1.5f, 2.0f, -3.0f, 0.0f, 0.25f, 10.0f}).view({2, 3});
  m.colors = at::tensor({255, 0, 10, 1, 2, 3}, at::kByte).view({2, 3});
  write_colmap_text(dir / "model", m);
  const auto back = read_colmap_text(dir / "model");
  ASSERT_EQ(back.cameras.size(), 2u);
  ASSERT_EQ(back.images.size(), 2u);
  EXPECT_DOUBLE_EQ(back.cameras[0].fy, 301.25);
  EXPECT_EQ(back.cameras[1].width, 518);
  EXPECT_EQ(back.images[1].name, "CAM_BACK/000000.jpg");
  EXPECT_TRUE(back.images[1].cam_from_world.isApprox(m.images[1].cam_from_world, 1e-12));
  EXPECT_TRUE(at::allclose(back.points, m.points));
  EXPECT_TRUE(at::equal(back.colors, m.colors));
  test::write_bytes(dir / "model" / "cameras.txt", "1 OPENCV 10 10 1 1 1 1 0 0 0 0\n");
  expect_error([&] { read_colmap_text(dir / "model"); }, "cameras.txt", "only PINHOLE");
  // Ids and sizes beyond what an integer holds (a fuzz finding: the cast was undefined behaviour).
  write_colmap_text(dir / "model", m);
  test::write_bytes(dir / "model" / "images.txt", "211111111111111111111111111 1 0 0 0 0 0 0 1 a.jpg\n\n");
  expect_error([&] { read_colmap_text(dir / "model"); }, "images.txt", "IMAGE_ID must be a whole number");
  test::write_bytes(dir / "model" / "cameras.txt", "1 PINHOLE 518.5 294 1 1 1 1\n");
  expect_error([&] { read_colmap_text(dir / "model"); }, "cameras.txt", "width must be a whole number");
}

TEST(GeometryFiles, ColorizedDepthMarksInvalidPixelsBlack) {
  auto d = at::linspace(1, 50, 40).view({5, 8});
  d[2][3] = 0;
  const auto rgb = colorize_depth(d);
  ASSERT_EQ(rgb.sizes(), (at::IntArrayRef{3, 5, 8}));
  EXPECT_EQ(rgb.select(1, 2).select(1, 3).sum().item<int64_t>(), 0);
  EXPECT_FALSE(at::equal(rgb.select(2, 0), rgb.select(2, 7)));  // near and far differ
}

TEST(StreamFiles, EveryAppendLeavesAReadableFile) {
  ScratchDir dir;
  // A PLY grown in batches reads back after each one, while it is still open, and equals write_ply's.
  PlyAppender ply(dir / "cloud.ply");
  EXPECT_EQ(read_ply(dir / "cloud.ply").points.size(0), 0);
  const auto points = at::randn({25, 3});
  const auto colors = at::randint(0, 256, {25, 3}).to(at::kByte);
  ply.append(points.narrow(0, 0, 10), colors.narrow(0, 0, 10));
  EXPECT_TRUE(at::equal(read_ply(dir / "cloud.ply").points, points.narrow(0, 0, 10)));
  ply.append(points.narrow(0, 10, 0), colors.narrow(0, 10, 0));  // an empty batch changes nothing
  ply.append(points.narrow(0, 10, 15), colors.narrow(0, 10, 15));
  auto back = read_ply(dir / "cloud.ply");
  EXPECT_TRUE(at::equal(back.points, points));
  EXPECT_TRUE(at::equal(back.colors, colors));
  EXPECT_EQ(ply.vertices(), 25);
  write_ply(dir / "whole.ply", points, colors);
  EXPECT_TRUE(at::equal(read_ply(dir / "whole.ply").points, back.points));
  EXPECT_THROW(ply.append(at::zeros({3, 2})), trig::Error);
  // A TUM trajectory appended line by line reads back after each line.
  AppendFile tum(dir / "t.tum", tum_header());
  std::vector<TimedPose> poses;
  for (int i = 0; i < 3; ++i) {
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    m.topLeftCorner<3, 3>() = Eigen::AngleAxisd(0.3 * i, Eigen::Vector3d(0, 0.6, 0.8)).toRotationMatrix();
    m(0, 3) = 1000.123456789 + i;
    poses.push_back({0.5 * i, m});
    tum.append(tum_line(poses.back()));
    const auto read = read_tum_trajectory(dir / "t.tum");
    ASSERT_EQ(read.size(), static_cast<size_t>(i + 1));
    EXPECT_LT((read.back().world_from_cam - m).cwiseAbs().maxCoeff(), 1e-12);
  }
  write_tum_trajectory(dir / "whole.tum", poses);
  EXPECT_EQ(test::read_bytes(dir / "whole.tum"), test::read_bytes(dir / "t.tum"));
  // A folder that cannot be made is an error naming the file.
  test::write_bytes(dir / "file", "x");
  test::expect_error([&] { AppendFile(dir / "file" / "sub" / "a.txt"); }, (dir / "file" / "sub" / "a.txt").string(), "folder");
}

}  // namespace trig::io
