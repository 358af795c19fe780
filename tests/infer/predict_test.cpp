// Model outputs -> predictions (trig/infer/predict.h): the camera gauge of relative-pose training is
// removed, and points back-projected from depth with the predicted cameras reproduce the ground truth.

#include <gtest/gtest.h>

#include <ATen/ATen.h>

#include "trig/core/error.h"
#include "trig/infer/predict.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/pose_encoding.h"
#include "trig/geometry/transform.h"

namespace trig::infer {
namespace {

at::Tensor rotation(double x, double y, double z, double deg) {
  const double n = std::sqrt(x * x + y * y + z * z);
  return geometry::rotation_from_axis_angle(at::tensor({x / n, y / n, z / n}, at::kDouble),
                                            at::tensor(deg * 3.14159265358979323846 / 180.0, at::kDouble))
      .reshape({3, 3});
}

// T=2 frames of C=3 cameras at 12×16: a small rig (yaws 0, ±60°, 1.5 m baselines) driving 4 m forward.
struct Truth {
  int64_t T = 2, C = 3, H = 12, W = 16;
  at::Tensor cam_from_ref, intrinsics, depth, points;  // [S,4,4], [S,3,3], [S,H,W], [S,H,W,3]
};

Truth truth() {
  Truth g;
  const int64_t S = g.T * g.C;
  std::vector<at::Tensor> ref_from_cam;
  const double yaws[3] = {0, 60, -60};
  for (int64_t t = 0; t < g.T; ++t)
    for (int64_t c = 0; c < g.C; ++c)
      ref_from_cam.push_back(geometry::make_transform(rotation(0, 1, 0, yaws[c]),
                                                      at::tensor({1.5 * c, 0.1 * c, 4.0 * t}, at::kDouble)));
  g.cam_from_ref = geometry::invert_rigid(at::stack(ref_from_cam));
  // Principal point at the exact centre, as the pose encoding decodes it.
  g.intrinsics = at::tensor({14.0, 0.0, 8.0, 0.0, 13.0, 6.0, 0.0, 0.0, 1.0}, at::kDouble).view({1, 3, 3}).expand({S, 3, 3}).clone();
  g.depth = 3.0 + at::arange(S * g.H * g.W, at::kDouble).view({S, g.H, g.W}).remainder(17.0);
  g.points = geometry::points_in_ref_from_depth(g.depth, g.intrinsics, geometry::invert_rigid(g.cam_from_ref));
  return g;
}

// What a relative-pose-trained model outputs: the true cameras seen from another frame x, in units of
// `scale` (metric = true multiplies them back).
model::ModelOutputs outputs(const Truth& g, const at::Tensor& ref_from_x, double scale) {
  const int64_t S = g.T * g.C;
  const auto cam_from_x = at::matmul(g.cam_from_ref, ref_from_x);
  auto pose = geometry::pose_encoding_from_extrinsics(cam_from_x, g.intrinsics, g.H, g.W);
  pose.narrow(-1, 0, 3).div_(scale);
  model::ModelOutputs out;
  out.pose_enc = pose.to(at::kFloat).unsqueeze(0);
  out.depth = (g.depth / scale).to(at::kFloat).view({1, S, g.H, g.W, 1});
  out.depth_conf = at::ones({1, S, g.H, g.W});
  out.world_points = at::full({1, S, g.H, g.W, 3}, 7.0);  // a point head that has learned nothing
  out.world_points_conf = at::full({1, S, g.H, g.W}, 2.0);
  out.scale = at::full({1}, scale);
  out.metric = true;
  return out;
}

TEST(Predict, CamFromView0PutsView0AtTheIdentityAndKeepsRelativePoses) {
  const auto g = truth();
  const auto ref_from_x = geometry::make_transform(rotation(1, 2, 3, 100), at::tensor({3.0, -2.0, 5.0}, at::kDouble));
  const auto fixed = cam_from_view0(at::matmul(g.cam_from_ref, ref_from_x));
  EXPECT_TRUE(at::allclose(fixed, g.cam_from_ref, 0, 1e-12));
  EXPECT_TRUE(at::allclose(fixed[0], at::eye(4, at::kDouble), 0, 1e-12));
  EXPECT_THROW(cam_from_view0(at::zeros({4, 4})), trig::Error);
}

TEST(Predict, DepthPointsUndoTheGaugeAndMatchTheGroundTruth) {
  const auto g = truth();
  // The gauge of a relative-pose model: view 0 100° and 6 m away from the identity.
  const auto ref_from_x = geometry::make_transform(rotation(1, 2, 3, 100), at::tensor({3.0, -2.0, 5.0}, at::kDouble));
  const auto out = outputs(g, ref_from_x, 2.5);
  const auto frames = at::arange(g.T, at::kLong);
  const auto p = prediction_from_outputs(out, g.T, g.H, g.W, frames, "depth");
  ASSERT_EQ(p.points.sizes(), (std::vector<int64_t>{g.T, g.C, g.H, g.W, 3}));
  EXPECT_TRUE(at::allclose(p.cam_from_ref.reshape({-1, 4, 4}).to(at::kDouble), g.cam_from_ref, 0, 1e-4));
  EXPECT_TRUE(at::allclose(p.depth.reshape({-1, g.H, g.W}).to(at::kDouble), g.depth, 1e-6, 1e-5));
  const auto err = (p.points.reshape({-1, g.H, g.W, 3}).to(at::kDouble) - g.points).abs().max().item<double>();
  EXPECT_LT(err, 1e-3) << "max point error (m), points up to ~25 m";
  // Without the gauge fix the same depth would land metres away: the test can fail.
  const auto raw = geometry::points_in_ref_from_depth(g.depth, g.intrinsics,
                                                      geometry::invert_rigid(at::matmul(g.cam_from_ref, ref_from_x)));
  EXPECT_GT((raw - g.points).abs().max().item<double>(), 1.0);
  // The point head's map is passed through (× the scale) with its confidence.
  const auto h = prediction_from_outputs(out, g.T, g.H, g.W, frames, "head");
  EXPECT_TRUE(at::allclose(h.points, at::full_like(h.points, 7.0 * 2.5)));
  EXPECT_TRUE(at::allclose(h.points_conf, at::full_like(h.points_conf, 2.0)));
  EXPECT_TRUE(at::allclose(h.cam_from_ref, p.cam_from_ref));
  EXPECT_THROW(prediction_from_outputs(out, g.T, g.H, g.W, frames, "lidar"), trig::Error);
  EXPECT_THROW(prediction_from_outputs(out, 4, g.H, g.W, frames, "depth"), trig::Error);  // 6 views are not 4 frames
  EXPECT_THROW(prediction_from_outputs(out, 0, g.H, g.W, frames, "depth"), trig::Error);
}

// A model without a depth or camera head is refused naming the config key, not with an undefined tensor.
TEST(Predict, AMissingHeadIsNamed) {
  const auto g = truth();
  const auto frames = at::arange(g.T, at::kLong);
  const auto expect_named = [&](model::ModelOutputs out, const std::string& key) {
    try {
      prediction_from_outputs(out, g.T, g.H, g.W, frames, "depth");
      ADD_FAILURE() << "no error without " << key;
    } catch (const trig::Error& e) {
      EXPECT_EQ(e.field(), key) << e.what();
    }
  };
  auto no_depth = outputs(g, at::eye(4, at::kDouble), 2.0);
  no_depth.depth = at::Tensor();
  no_depth.depth_conf = at::Tensor();
  expect_named(no_depth, "model.dpt.depth");
  auto no_camera = outputs(g, at::eye(4, at::kDouble), 2.0);
  no_camera.pose_enc = at::Tensor();
  expect_named(no_camera, "model.camera_head.enabled");
}

}  // namespace
}  // namespace trig::infer
