#include <gtest/gtest.h>

#include "trig/geometry/camera.h"
#include "trig/geometry/transform.h"

#include <array>
#include <vector>

#include "trig/core/error.h"

namespace trig::geometry {
namespace {
at::Tensor intrinsics(double fx, double fy, double cx, double cy) {
  return at::tensor({fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0}, at::kDouble).view({3, 3});
}
}  // namespace

TEST(Camera, DepthToPointsHandComputed) {
  const auto k = intrinsics(2.0, 4.0, 1.0, 0.5);
  auto depth = at::full({2, 3}, 2.0, at::kDouble);
  depth[0][0] = 0.0;
  const auto pts = points_in_cam_from_depth(depth, k);
  ASSERT_EQ(pts.sizes(), (at::IntArrayRef{2, 3, 3}));
  // Pixel (u=2, v=1), d=2: x = (2−1)·2/2 = 1, y = (1−0.5)·2/4 = 0.25, z = 2.
  EXPECT_TRUE(at::allclose(pts[1][2], at::tensor({1.0, 0.25, 2.0}, at::kDouble)));
  EXPECT_TRUE(at::allclose(pts[0][0], at::zeros({3}, at::kDouble)));  // depth 0 stays at the origin
  EXPECT_NEAR(ray_depth(pts)[1][2].item<double>(), std::sqrt(1 + 0.0625 + 4), 1e-12);
}

TEST(Camera, UnprojectThenProjectRecoversPixels) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(9);
  const auto depth = 1 + 50 * at::rand({2, 5, 7}, gen, at::kDouble);
  const auto k = intrinsics(300, 310, 3.5, 2.2).expand({2, 3, 3});
  const auto pts = points_in_cam_from_depth(depth, k);
  const auto uv = project_points(k.unsqueeze(1), pts.reshape({2, 35, 3}));
  const auto u = at::arange(7, at::kDouble).repeat({5});
  const auto v = at::arange(5, at::kDouble).repeat_interleave(7);
  EXPECT_LT((uv.select(-1, 0) - u).abs().max().item<double>(), 1e-9);
  EXPECT_LT((uv.select(-1, 1) - v).abs().max().item<double>(), 1e-9);
}

TEST(Camera, PointsInReferenceFrame) {
  const auto k = intrinsics(1, 1, 0, 0);
  const auto depth = at::ones({1, 1}, at::kDouble);
  // ref_from_cam: camera 10 m ahead of the reference along z, rotated 90° about y.
  const auto r = at::tensor({0.0, 0.0, 1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0}, at::kDouble).view({3, 3});
  const auto ref_from_cam = make_transform(r, at::tensor({0.0, 0.0, 10.0}, at::kDouble));
  const auto p = points_in_ref_from_depth(depth, k, ref_from_cam);
  // Point (0,0,1) in the camera -> R·(0,0,1) + t = (1, 0, 10).
  EXPECT_TRUE(at::allclose(p.view({3}), at::tensor({1.0, 0.0, 10.0}, at::kDouble)));
}

TEST(Camera, PointsInReferenceFrameBatchedOverTwoLeadingDims) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(4);
  const auto depth = 1 + at::rand({2, 3, 4, 5}, gen, at::kDouble);
  const auto k = intrinsics(3, 3, 2, 1.5);
  std::vector<at::Tensor> poses;
  for (int i = 0; i < 6; ++i) poses.push_back(make_transform(at::eye(3, at::kDouble), at::tensor({1.0 * i, 0.0, 0.0}, at::kDouble)));
  const auto ref_from_cam = at::stack(poses).view({2, 3, 4, 4});
  const auto p = points_in_ref_from_depth(depth, k, ref_from_cam);
  ASSERT_EQ(p.sizes(), (at::IntArrayRef{2, 3, 4, 5, 3}));
  // View (1,2) is translated by 5 m in x.
  const auto cam = points_in_cam_from_depth(depth[1][2], k);
  EXPECT_TRUE(at::allclose(p[1][2].select(-1, 0), cam.select(-1, 0) + 5.0));
}

TEST(Camera, ClipScale) {
  const auto eye = at::eye(4, at::kDouble);
  EXPECT_DOUBLE_EQ(clip_scale(eye.view({1, 4, 4})).item<double>(), 1.0);  // a single view
  // Views: the reference, a camera centred at (3,4,0) (rotated), one centred at (0,0,1).
  const auto r = rotation_from_axis_angle(at::tensor({0.0, 1.0, 0.0}, at::kDouble), at::scalar_tensor(0.7, at::kDouble));
  const auto ref_from_cam1 = make_transform(r, at::tensor({3.0, 4.0, 0.0}, at::kDouble));
  const auto ref_from_cam2 = make_transform(at::eye(3, at::kDouble), at::tensor({0.0, 0.0, 1.0}, at::kDouble));
  const auto cam_from_ref = at::stack({eye, invert_rigid(ref_from_cam1), invert_rigid(ref_from_cam2)});
  EXPECT_NEAR(clip_scale(cam_from_ref).item<double>(), (5.0 + 1.0) / 2, 1e-12);
  EXPECT_TRUE(at::allclose(camera_centers(cam_from_ref)[1], at::tensor({3.0, 4.0, 0.0}, at::kDouble)));
  // Batched, and clamped when every camera sits at the origin.
  const auto batch = at::stack({cam_from_ref, eye.expand({3, 4, 4})});
  const auto s = clip_scale(batch);
  EXPECT_NEAR(s[0].item<double>(), 3.0, 1e-12);
  EXPECT_DOUBLE_EQ(s[1].item<double>(), kMinClipScale);
}

// A 3-camera rig (centres (0,0,0), (1,0,0), (0,0,2) in the reference camera's frame) driving straight
// ahead at `speed` m per frame for T frames: the rig scale is (1 + 2) / 2 whatever T and the speed,
// while the clip scale grows with both (docs/learning.md).
at::Tensor driving_clip(int64_t frames, double speed) {
  std::vector<at::Tensor> views;
  const std::vector<std::array<double, 3>> rig{{0, 0, 0}, {1, 0, 0}, {0, 0, 2}};
  for (int64_t t = 0; t < frames; ++t) {
    for (const auto& c : rig) {
      const auto ref_from_cam =
          make_transform(at::eye(3, at::kDouble), at::tensor({c[0], c[1], c[2] + speed * static_cast<double>(t)}, at::kDouble));
      views.push_back(invert_rigid(ref_from_cam));
    }
  }
  return at::stack(views);
}

TEST(Camera, RigScaleDependsOnTheRigOnly) {
  for (const int64_t frames : {1, 2, 8}) {
    for (const double speed : {0.0, 2.5, 7.5}) {
      const auto clip = driving_clip(frames, speed);
      EXPECT_NEAR(rig_scale(clip, 3).item<double>(), 1.5, 1e-12) << frames << " frames at " << speed;
      EXPECT_NEAR(scale_of(clip, 3, "rig").item<double>(), 1.5, 1e-12);
      EXPECT_TRUE(at::equal(scale_of(clip, 3, "clip"), clip_scale(clip)));
    }
  }
  EXPECT_GT(clip_scale(driving_clip(8, 7.5)).item<double>(), 5 * clip_scale(driving_clip(2, 2.5)).item<double>());
  // One camera: the rig has no baseline, the clip scale stands in.
  const auto mono = driving_clip(4, 2.0).index_select(0, at::tensor({0, 3, 6, 9}, at::kLong));
  EXPECT_TRUE(at::equal(rig_scale(mono, 1), clip_scale(mono)));
  EXPECT_THROW(rig_scale(driving_clip(2, 1.0), 4), c10::Error);  // 6 views are not frames of 4
  EXPECT_THROW(scale_of(mono, 1, "trajectory"), Error);
  // A degenerate rig (every camera at camera 0's centre, as invalid frame-0 poses replaced by the
  // identity give) is an error that says so, not a scale clamped to 1e-3.
  const auto coincident = at::eye(4, at::kDouble).expand({6, 4, 4}).clone();
  try {
    (void)rig_scale(coincident, 3);
    ADD_FAILURE() << "a rig of coincident cameras got a scale";
  } catch (const c10::Error& e) {
    EXPECT_NE(std::string(e.what()).find("degenerate rig"), std::string::npos) << e.what();
  }
}

}  // namespace trig::geometry

namespace trig::geometry {
TEST(Camera, VoxelDownsampleKeepsTheFirstPointPerVoxel) {
  const auto pts = at::tensor({0.1, 0.1, 0.1,   // voxel (0,0,0)
                               0.9, 0.2, 0.3,   // same voxel, later: dropped
                               1.5, 0.0, 0.0,   // voxel (1,0,0)
                               -0.5, 0.0, 0.0,  // voxel (-1,0,0)
                               1.2, 0.9, 0.1},  // voxel (1,0,0) again: dropped
                              at::kDouble)
                       .view({5, 3});
  const auto idx = voxel_downsample_indices(pts, 1.0);
  EXPECT_TRUE(at::equal(idx, at::tensor({0, 2, 3}, at::kLong))) << idx;
  // The grid is anchored at the origin: with 100 m voxels, x = -0.5 is still a voxel of its own.
  EXPECT_EQ(voxel_downsample_indices(pts, 100.0).size(0), 2);
}
}  // namespace trig::geometry
