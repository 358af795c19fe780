#include <gtest/gtest.h>

#include "trig/core/error.h"
#include "trig/data/lidar.h"
#include "trig/data/transforms.h"

namespace trig::data {
namespace {
Eigen::Matrix3d pinhole(double f, double cx, double cy) {
  Eigen::Matrix3d k;
  k << f, 0, cx, 0, f, cy, 0, 0, 1;
  return k;
}
Eigen::Vector2d project(const Eigen::Matrix3d& k, const Eigen::Vector3d& p) {
  const Eigen::Vector3d q = k * p;
  return {q.x() / q.z(), q.y() / q.z()};
}
}  // namespace

TEST(Transforms, ResizedHeightsOfTheDatasets) {
  ResizeOptions o;
  EXPECT_EQ(resized_height(1600, 900, o), 294);   // nuScenes (16:9 -> the paper's 518x294)
  EXPECT_EQ(resized_height(1920, 1080, o), 294);  // OpenScene
  EXPECT_EQ(resized_height(960, 540, o), 294);    // the prepared size
  EXPECT_EQ(resized_height(1242, 375, o), 154);   // KITTI
  EXPECT_EQ(resized_height(576, 384, o), 350);    // Waymo prepared
  ResizeOptions bad;
  bad.height = 300;
  EXPECT_THROW(bad.check(), Error);
}

TEST(Transforms, A3dPointKeepsItsRelativePlaceThroughResizeAndCrop) {
  const Eigen::Matrix3d k0 = pinhole(1260, 816.3, 491.1);
  ResizeOptions o;
  o.height = 266;  // crop 294 -> 266: 14 rows, top = 14
  const auto image = at::zeros({3, 900, 1600});
  const auto view = to_model_input(image, {}, k0, o);
  ASSERT_EQ(view.image.sizes(), (at::IntArrayRef{3, 266, 518}));
  for (const Eigen::Vector3d p : {Eigen::Vector3d(1.2, -0.4, 8.0), Eigen::Vector3d(-3.0, 1.0, 20.0)}) {
    const auto a = project(k0, p), b = project(view.K, p);
    // Pixel edges map to edges: (u + ½)/W is preserved; rows also lose the 14 cropped at the top.
    EXPECT_NEAR((b.x() + 0.5) / 518.0, (a.x() + 0.5) / 1600.0, 1e-12);
    EXPECT_NEAR(b.y() + 14 + 0.5, (a.y() + 0.5) * 294.0 / 900.0, 1e-9);
  }
  // The content moves with the geometry: a bright 40x40 block centred on a projected point.
  auto img = at::zeros({3, 900, 1600});
  const Eigen::Vector3d p(2.0, 0.5, 10.0);
  const auto a = project(k0, p);
  img.narrow(1, static_cast<int64_t>(a.y()) - 20, 40).narrow(2, static_cast<int64_t>(a.x()) - 20, 40).fill_(1.0);
  const auto v = to_model_input(img, {}, k0, o);
  const auto b = project(v.K, p);
  EXPECT_GT(v.image[0][static_cast<int64_t>(std::round(b.y()))][static_cast<int64_t>(std::round(b.x()))].item<float>(), 0.9f);
  // Padding shifts the principal point down and fills with the pad value.
  ResizeOptions tall;
  tall.height = 322;  // 294 -> 322: pad 14 rows, 14 on top
  const auto padded = to_model_input(at::zeros({3, 900, 1600}), at::ones({900, 1600}), k0, tall);
  EXPECT_NEAR(padded.K(1, 2), (491.1 + 0.5) * 294.0 / 900.0 - 0.5 + 14, 1e-9);
  EXPECT_FLOAT_EQ(padded.image[1][3][100].item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(padded.depth[3][100].item<float>(), 0.0f);   // padded depth is invalid
  EXPECT_FLOAT_EQ(padded.depth[160][100].item<float>(), 1.0f);
}

TEST(Transforms, DepthKeepsTheNearestValidValue) {
  // 4x4 -> 2x2: each target keeps the minimum valid value of its 2x2 block; an all-invalid block stays 0.
  const auto d = at::tensor({5.f, 0.f, 9.f, 8.f,   //
                             7.f, 6.f, 0.f, 0.f,   //
                             0.f, 0.f, 3.f, 4.f,   //
                             0.f, 0.f, 2.f, 10.f})
                     .view({4, 4});
  const auto small = resize_depth_nearest_valid(d, 2, 2);
  EXPECT_TRUE(at::equal(small, at::tensor({5.f, 8.f, 0.f, 2.f}).view({2, 2}))) << small;
  // Upsampling replicates the nearest source pixel; holes stay holes (no interpolation across them).
  const auto big = resize_depth_nearest_valid(at::tensor({1.f, 0.f, 0.f, 4.f}).view({2, 2}), 4, 4);
  EXPECT_TRUE(at::equal(big, at::tensor({1.f, 1.f, 0.f, 0.f, 1.f, 1.f, 0.f, 0.f, 0.f, 0.f, 4.f, 4.f, 0.f, 0.f, 4.f, 4.f}).view({4, 4})))
      << big;
  // A sparse LiDAR-like map: every output value is one of the input values.
  auto gen = at::make_generator<at::CPUGeneratorImpl>(1);
  auto sparse = (at::rand({90, 160}, gen) < 0.05).to(at::kFloat) * (1 + 50 * at::rand({90, 160}, gen));
  const auto out = resize_depth_nearest_valid(sparse, 29, 51);
  const auto vals = out.masked_select(out > 0);
  const auto src = sparse.masked_select(sparse > 0);
  for (int64_t i = 0; i < vals.size(0); ++i) EXPECT_TRUE((src == vals[i]).any().item<bool>());
  EXPECT_GE(vals.min().item<float>(), src.min().item<float>());
}

TEST(Lidar, ProjectionKeepsTheNearestPointPerPixelInRange) {
  Eigen::Matrix3d k;
  k << 100, 0, 5, 0, 100, 4, 0, 0, 1;
  // (x,y,z) -> (u,v) = (100x/z + 5, 100y/z + 4), rounded.
  const auto pts = at::tensor({0.0, 0.0, 10.0,      // (5,4) at 10 m
                               0.001, 0.0, 8.0,     // (5.0125 -> 5, 4) at 8 m: nearer, wins
                               0.2, -0.1, 20.0,     // (6, 3.5): torch rounds half to even -> row 4
                               0.0, 0.0, 0.5,       // too near (z <= 1)
                               0.0, 0.0, 151.0,     // too far (z >= 150)
                               5.0, 0.0, 2.0,       // off the image (u = 255)
                               0.0, 0.0, -3.0},     // behind the camera
                              at::kDouble)
                       .view({7, 3});
  const auto d = depth_from_points(pts, k, 10, 8);
  EXPECT_FLOAT_EQ(d[4][5].item<float>(), 8.0f);
  EXPECT_FLOAT_EQ(d[4][6].item<float>(), 20.0f);  // u = 100·0.2/20 + 5 = 6, v = −0.5 + 4 = 3.5 -> 4
  EXPECT_EQ((d > 0).sum().item<int64_t>(), 2);
  const auto m = scatter_min(4, at::tensor({2, 0, 2, 2}, at::kLong), at::tensor({3.f, 1.f, 0.5f, 7.f}));
  EXPECT_FLOAT_EQ(m[2].item<float>(), 0.5f);
  EXPECT_FLOAT_EQ(m[0].item<float>(), 1.f);
  EXPECT_TRUE(std::isinf(m[1].item<float>()));
}

TEST(Transforms, ColorJitterIsSeededAndBounded) {
  const auto images = at::rand({2, 3, 3, 8, 8});
  ColorJitterOptions o;
  EXPECT_TRUE(at::equal(color_jitter(images, o, at::make_generator<at::CPUGeneratorImpl>(1)), images));  // p = 0
  o.probability = 1.0;
  const auto a = color_jitter(images, o, at::make_generator<at::CPUGeneratorImpl>(7));
  const auto b = color_jitter(images, o, at::make_generator<at::CPUGeneratorImpl>(7));
  EXPECT_TRUE(at::equal(a, b));
  EXPECT_FALSE(at::equal(a, images));
  EXPECT_GE(a.min().item<float>(), 0.f);
  EXPECT_LE(a.max().item<float>(), 1.f);
}

}  // namespace trig::data
