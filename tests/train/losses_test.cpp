// Losses against hand-computed values (trig/train/losses.h).

#include <gtest/gtest.h>

#include <cmath>

#include "trig/core/error.h"
#include "trig/data/scene.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/pose_encoding.h"
#include "trig/geometry/transform.h"
#include "trig/train/losses.h"

namespace trig::train {
namespace {

at::Tensor translation_pose(double x, double y, double z) {
  auto m = at::eye(4, at::kDouble);
  m[0][3] = x;
  m[1][3] = y;
  m[2][3] = z;
  return m;
}

at::Tensor rotation_pose(double axis_x, double axis_y, double axis_z, double angle) {
  auto m = at::eye(4, at::kDouble);
  const auto axis = at::tensor({axis_x, axis_y, axis_z}, at::kDouble);
  m.narrow(0, 0, 3).narrow(1, 0, 3).copy_(geometry::rotation_from_axis_angle(axis / axis.norm(), at::scalar_tensor(angle, at::kDouble)));
  return m;
}

TEST(Losses, HuberMatchesHandValues) {
  // δ = 0.1: 0.5·0.05² = 0.00125; 0.1·(0.2 − 0.05) = 0.015; 0.1·(0.3 − 0.05) = 0.025.
  const auto e = at::tensor({0.05, -0.2, 0.3}, at::kDouble);
  EXPECT_NEAR(huber_loss(e, 0.1).item<double>(), (0.00125 + 0.015 + 0.025) / 3, 1e-15);
  // Continuous at the knee: 0.5·δ² on both sides.
  EXPECT_NEAR(huber_loss(at::tensor({0.1}, at::kDouble), 0.1).item<double>(), 0.005, 1e-15);
}

TEST(Losses, GeodesicAngleExactAndDifferentiableAtZero) {
  const auto r = rotation_pose(0.3, -1.0, 0.5, 0.3).narrow(0, 0, 3).narrow(1, 0, 3);
  const auto big = rotation_pose(1, 2, 3, 2.5).narrow(0, 0, 3).narrow(1, 0, 3);
  const auto eye = at::eye(3, at::kDouble);
  EXPECT_NEAR(geodesic_angle(r, eye).item<double>(), 0.3, 1e-12);
  EXPECT_NEAR(geodesic_angle(big, eye).item<double>(), 2.5, 1e-12);
  EXPECT_NEAR(geodesic_angle(r.matmul(big), big).item<double>(), 0.3, 1e-12);
  // Exactly zero for equal rotations, with a finite (zero) gradient there.
  auto x = r.clone().requires_grad_(true);
  const auto a = geodesic_angle(x, r);
  EXPECT_EQ(a.item<double>(), 0.0);
  a.backward();
  EXPECT_TRUE(at::isfinite(x.grad()).all().item<bool>());
}

TEST(Losses, PairEnumeration) {
  // T = 3, C = 2, time-major views s = t·C + c.
  const auto traj = trajectory_pairs(3, 2, false);
  EXPECT_EQ(traj.first.numel(), 2 * 3 * 2);
  EXPECT_EQ(trajectory_pairs(3, 2, true).first.numel(), 3 * 2);
  const auto rig = rig_pairs(3, 2, false);
  EXPECT_EQ(rig.first.numel(), 3 * 2 * 1);
  EXPECT_EQ(rig_pairs(3, 2, true).first.numel(), 2);
  for (int64_t i = 0; i < traj.first.numel(); ++i) {
    const auto a = traj.first[i].item<int64_t>(), b = traj.second[i].item<int64_t>();
    EXPECT_EQ(a % 2, b % 2) << "trajectory pairs share the camera";
    EXPECT_NE(a / 2, b / 2) << "trajectory pairs differ in time";
  }
  for (int64_t i = 0; i < rig.first.numel(); ++i) {
    const auto a = rig.first[i].item<int64_t>(), b = rig.second[i].item<int64_t>();
    EXPECT_EQ(a / 2, b / 2) << "rig pairs share the time";
    EXPECT_NE(a % 2, b % 2) << "rig pairs differ in camera";
  }
}

TEST(Losses, RelativePoseLossHandValues) {
  LossOptions o;
  // One camera, two frames: gt E1 = translate(1,0,0); prediction translate(1.05, 0, 0.2).
  const auto gt = at::stack({at::eye(4, at::kDouble), translation_pose(1, 0, 0)}).unsqueeze(0);
  const auto pred = at::stack({at::eye(4, at::kDouble), translation_pose(1.05, 0, 0.2)}).unsqueeze(0);
  const auto valid = at::ones({1, 2}, at::kBool);
  const auto pairs = trajectory_pairs(2, 1, false);
  const auto l = relative_pose_loss(pred, gt, valid, pairs, o);
  // rel(0,1) errors (−0.05, 0, −0.2), rel(1,0) errors (0.05, 0, 0.2): Huber sum 2·0.00125 + 2·0.015 over 6.
  const double huber = (2 * 0.00125 + 2 * 0.015) / 6;
  EXPECT_NEAR(l.translation.item<double>(), huber, 1e-12);
  EXPECT_NEAR(l.rotation.item<double>(), 0.0, 1e-12);
  EXPECT_NEAR(l.total.item<double>(), 10 * huber, 1e-12);

  // A 2° rotation of frame 1 about y (no translation error): angle 2° on both pairs, ×0.1.
  const double angle = 2.0 * M_PI / 180.0;
  const auto pred_r = at::stack({at::eye(4, at::kDouble), rotation_pose(0, 1, 0, angle).matmul(translation_pose(1, 0, 0))}).unsqueeze(0);
  const auto gt_r = at::stack({at::eye(4, at::kDouble), translation_pose(1, 0, 0)}).unsqueeze(0);
  const auto lr = relative_pose_loss(pred_r, gt_r, valid, pairs, o);
  EXPECT_NEAR(lr.rotation.item<double>(), angle, 1e-12);
  // The rotated pose also moves the translation of rel(1,0) = E1: R_y(2°)·(1,0,0) − (1,0,0).
  const double ex = std::cos(angle) - 1, ez = -std::sin(angle);
  auto h = [](double e) { return std::abs(e) < 0.1 ? 0.5 * e * e : 0.1 * (std::abs(e) - 0.05); };
  // rel(0,1) = E1⁻¹ has translation −R_yᵀ·R_y·(1,0,0) = (−1,0,0): no error there.
  EXPECT_NEAR(lr.translation.item<double>(), (h(ex) + h(ez)) / 6, 1e-12);
  EXPECT_NEAR(lr.total.item<double>(), 10 * (h(ex) + h(ez)) / 6 + 0.1 * angle, 1e-12);
}

TEST(Losses, RelativePoseLossZeroForPerfectAndInvariantToCommonMotion) {
  LossOptions o;
  at::manual_seed(3);
  // A random clip: T = 3, C = 2 (6 views) with random rigid cam_from_ref.
  std::vector<at::Tensor> poses;
  for (int i = 0; i < 6; ++i) {
    auto axis = at::randn({3}, at::kDouble);
    poses.push_back(rotation_pose(axis[0].item<double>(), axis[1].item<double>(), axis[2].item<double>(), 0.4 * i)
                        .matmul(translation_pose(0.3 * i, -0.2, 0.1 * i)));
  }
  const auto gt = at::stack(poses).unsqueeze(0);
  const auto valid = at::ones({1, 6}, at::kBool);
  for (const auto& pairs : {trajectory_pairs(3, 2, false), rig_pairs(3, 2, false)}) {
    const auto zero = relative_pose_loss(gt, gt, valid, pairs, o);
    EXPECT_EQ(zero.total.item<double>(), 0.0);

    // A prediction with errors, and both moved by the same rigid transform of the reference frame
    // (cam_from_ref·ref_from_new): relative poses, and so the loss, are unchanged.
    auto pred = gt.clone();
    pred[0][3] = pred[0][3].matmul(rotation_pose(1, 0, 1, 0.05)).matmul(translation_pose(0.1, 0.02, -0.3));
    const auto g = rotation_pose(0.2, 0.7, -0.4, 1.1).matmul(translation_pose(5, -3, 2));
    const auto a = relative_pose_loss(pred, gt, valid, pairs, o);
    const auto b = relative_pose_loss(pred.matmul(g), gt.matmul(g), valid, pairs, o);
    EXPECT_GT(a.total.item<double>(), 1e-3);
    EXPECT_NEAR(a.total.item<double>(), b.total.item<double>(), 1e-12);
  }
  // Invalid views take their pairs out: with view 3 invalid, its error does not count.
  auto pred = gt.clone();
  pred[0][3] = pred[0][3].matmul(translation_pose(1, 1, 1));
  auto valid3 = valid.clone();
  valid3[0][3] = false;
  EXPECT_EQ(relative_pose_loss(pred, gt, valid3, trajectory_pairs(3, 2, false), o).total.item<double>(), 0.0);
}

TEST(Losses, GradientLossHandValues) {
  // One row [0, 1, 3] against zeros: |1 − 0| + |3 − 1| = 3 over 3 valid pixels.
  const auto pred = at::tensor({0.0, 1.0, 3.0}, at::kDouble).view({1, 1, 3, 1});
  const auto gt = at::zeros_like(pred);
  EXPECT_NEAR(gradient_loss(pred, gt, at::ones({1, 1, 3}, at::kBool)).item<double>(), 1.0, 1e-15);
  // The middle pixel invalid: no neighbouring valid pair remains; 2 valid pixels.
  auto mask = at::ones({1, 1, 3}, at::kBool);
  mask[0][0][1] = false;
  EXPECT_EQ(gradient_loss(pred, gt, mask).item<double>(), 0.0);
  // A column (H = 3, W = 1) gives the same by symmetry.
  EXPECT_NEAR(gradient_loss(pred.view({1, 3, 1, 1}), gt.view({1, 3, 1, 1}), at::ones({1, 3, 1}, at::kBool)).item<double>(), 1.0, 1e-15);
}

TEST(Losses, RegressionLossHandValues) {
  LossOptions o;
  o.valid_quantile = 0;
  o.gradient_scales = 0;
  // Two valid pixels with |err| 1 and 2 and confidences 2 and 1; a third pixel is masked out.
  const auto pred = at::tensor({1.0, 2.0, 50.0}, at::kDouble).view({1, 1, 1, 3, 1});
  const auto gt = at::zeros_like(pred);
  const auto conf = at::tensor({2.0, 1.0, 7.0}, at::kDouble).view({1, 1, 1, 3});
  auto mask = at::ones({1, 1, 1, 3}, at::kBool);
  mask[0][0][0][2] = false;
  const auto l = regression_loss(pred, gt, mask, conf, o);
  // conf term: γ·err·c − α·log c = 1·1·2 − 0.2·ln 2 and 1·2·1 − 0.
  EXPECT_NEAR(l.conf.item<double>(), ((2 - 0.2 * std::log(2.0)) + 2) / 2, 1e-12);
  EXPECT_NEAR(l.reg.item<double>(), 1.5, 1e-12);
  // Three channels: err is the Euclidean norm (3-4-0 -> 5).
  const auto p3 = at::tensor({3.0, 4.0, 0.0}, at::kDouble).view({1, 1, 1, 1, 3});
  const auto l3 = regression_loss(p3, at::zeros_like(p3), at::ones({1, 1, 1, 1}, at::kBool), at::ones({1, 1, 1, 1}, at::kDouble), o);
  EXPECT_NEAR(l3.reg.item<double>(), 5.0, 1e-12);
}

TEST(Losses, QuantileFilterMatchesVggt) {
  // 2000 values 0, 0.01, …, 19.99: k = round(0.98·1999) + 1 = 1960, threshold 19.59; 1959 values kept.
  const auto v = at::arange(2000, at::kDouble) * 0.01;
  const auto kept = filter_by_quantile(v, 0.98);
  EXPECT_EQ(kept.numel(), 1959);
  EXPECT_NEAR(kept.max().item<double>(), 19.58, 1e-12);
  // Values are clamped at 100 first: with 0..1999 the threshold is 100 and only 100 values are below
  // it, too few (<= 1000) to filter, so VGGT keeps everything (clamped).
  const auto clamped = filter_by_quantile(at::arange(2000, at::kDouble), 0.98);
  EXPECT_EQ(clamped.numel(), 2000);
  EXPECT_EQ(clamped.max().item<double>(), 100.0);
  // Up to 1000 elements: untouched.
  EXPECT_EQ(filter_by_quantile(at::arange(1000, at::kDouble), 0.98).numel(), 1000);
}

// A clip with known geometry: 2 frames × 2 cameras, constant depth.
data::Batch known_batch(double depth_value) {
  data::Clip c;
  const int64_t h = 4, w = 6;
  c.images = at::zeros({2, 2, 3, h, w});
  auto k = at::eye(3, at::kDouble);
  k[0][0] = 5;
  k[1][1] = 5;
  k[0][2] = 3;
  k[1][2] = 2;
  c.intrinsics = k.expand({2, 2, 3, 3}).clone();
  c.ego_from_cam = at::stack({at::eye(4, at::kDouble), rotation_pose(0, 1, 0, 1.2).matmul(translation_pose(0.5, 0, 0))});
  c.world_from_ego = at::stack({translation_pose(100, 20, 3), translation_pose(104, 20, 3)});
  c.depth = at::full({2, 2, h, w}, depth_value);
  c.depth[1][1][0][0] = 0;  // one pixel without ground truth
  c.dataset = "test";
  c.scene = "known";
  c.frame_indices = {0, 1};
  c.timestamps_us = {0, 500000};
  c.camera_names = {"front", "left"};
  return data::collate({c});
}

TEST(Losses, TargetsAreNormalisedByTheClipScale) {
  LossOptions o;
  const auto batch = known_batch(5.0);
  const auto t = make_targets(batch, o, c10::kCPU);
  ASSERT_EQ(t.frames, 2);
  ASSERT_EQ(t.cameras, 2);
  const double s = geometry::clip_scale(batch.cam_from_ref.reshape({1, 4, 4, 4})).item<double>();
  EXPECT_NEAR(t.scale.item<double>(), s, 1e-12);
  EXPECT_GT(s, 1.0);
  EXPECT_NEAR(t.depth[0][0][1][1].item<double>(), 5.0 / s, 1e-6);
  EXPECT_FALSE(t.mask[0][3][0][0].item<bool>());
  EXPECT_EQ(t.mask.sum().item<int64_t>(), 4 * 24 - 1);
  // View 0 is the reference: its points are its camera points / s. Pixel (u=3, v=2) is the principal point.
  EXPECT_NEAR(t.points[0][0][2][3][2].item<double>(), 5.0 / s, 1e-6);
  EXPECT_NEAR(t.points[0][0][2][3][0].item<double>(), 0.0, 1e-6);
  // Translations are divided by s, rotations are not.
  const auto metric = batch.cam_from_ref.reshape({1, 4, 4, 4});
  EXPECT_NEAR(t.cam_from_ref[0][3][0][3].item<double>(), metric[0][3][0][3].item<double>() / s, 1e-6);
  EXPECT_NEAR(t.cam_from_ref[0][3][0][0].item<double>(), metric[0][3][0][0].item<double>(), 1e-6);
  // The prior stays metric.
  EXPECT_NEAR(t.prior.cam_from_ref[0][3][0][3].item<double>(), metric[0][3][0][3].item<double>(), 1e-5);
}

TEST(Losses, PerfectPosesGiveZeroPoseLossAndFiniteGradients) {
  LossOptions o;
  o.min_valid_pixels = 10;  // the clip has 95 valid pixels (VGGT's default of 100 would zero the depth loss)
  const auto batch = known_batch(5.0);
  const auto t = make_targets(batch, o, c10::kCPU);
  const auto gt_enc = geometry::pose_encoding_from_extrinsics(t.cam_from_ref, t.intrinsics, t.height, t.width);
  model::ModelOutputs out;
  std::vector<at::Tensor> leaves;
  for (int k = 0; k < 4; ++k) {
    leaves.push_back(gt_enc.clone().requires_grad_(true));
    out.pose_enc_list.push_back(leaves.back());
  }
  out.depth = t.depth.unsqueeze(-1).clone().requires_grad_(true);
  out.depth_conf = at::ones_like(t.depth).add_(1).requires_grad_(true);
  const auto terms = compute_losses(out, t, o);
  EXPECT_LT(terms.at("pose_traj").item<double>(), 1e-5);
  EXPECT_LT(terms.at("pose_rig").item<double>(), 1e-5);
  EXPECT_LT(terms.at("pose_fov").item<double>(), 1e-6);
  EXPECT_NEAR(terms.at("depth_reg").item<double>(), 0.0, 1e-7);
  // conf term at err 0: −α·log c with c = 2.
  EXPECT_NEAR(terms.at("depth_conf").item<double>(), -0.2 * std::log(2.0), 1e-6);
  terms.at("loss").backward();
  for (const auto& l : leaves) EXPECT_TRUE(at::isfinite(l.grad()).all().item<bool>());
  EXPECT_TRUE(at::isfinite(out.depth.grad()).all().item<bool>());

  // Iteration weights 0.6^(K−1−k)/K: an error only in iteration 0 counts 0.6³/4 of the same error in the last.
  auto with_error = [&](int k) {
    model::ModelOutputs o2;
    for (int i = 0; i < 4; ++i) {
      auto e = gt_enc.clone();
      if (i == k) e.select(1, 2).select(-1, 0).add_(0.5);  // view (t=1, c=0) only
      o2.pose_enc_list.push_back(e);
    }
    return compute_losses(o2, t, o).at("pose_traj").item<double>();
  };
  EXPECT_NEAR(with_error(0) / with_error(3), std::pow(0.6, 3), 1e-4);
}

TEST(Losses, VggtPoseLossIsL1OnTheEncoding) {
  LossOptions o;
  o.pose = "vggt";
  const auto t = make_targets(known_batch(5.0), o, c10::kCPU);
  const auto gt_enc = geometry::pose_encoding_from_extrinsics(t.cam_from_ref, t.intrinsics, t.height, t.width);
  model::ModelOutputs out;
  // One iteration, translation x off by 0.3 in every view: T = 0.3/3 per element mean, R = FL = 0.
  auto e = gt_enc.clone();
  e.select(-1, 0).add_(0.3);
  out.pose_enc_list.push_back(e);
  const auto terms = compute_losses(out, t, o);
  EXPECT_NEAR(terms.at("pose_T").item<double>(), 0.1, 1e-6);
  EXPECT_NEAR(terms.at("pose_R").item<double>(), 0.0, 1e-7);
  EXPECT_NEAR(terms.at("loss").item<double>(), 5.0 * 0.1, 1e-5);
}

TEST(Losses, OptionsAreChecked) {
  LossOptions o;
  o.pose = "vgt";
  EXPECT_THROW(o.check(), trig::Error);
  o = LossOptions{};
  o.huber_delta = 0;
  EXPECT_THROW(o.check(), trig::Error);
}

}  // namespace
}  // namespace trig::train
