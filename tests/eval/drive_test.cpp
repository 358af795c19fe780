// Drive metrics against values computed by hand on analytic trajectories.

#include <gtest/gtest.h>

#include <cmath>

#include "tests/support/shared_data.h"
#include "trig/eval/drive.h"
#include "trig/geometry/transform.h"

namespace trig::eval {
namespace {

Eigen::Matrix4d pose(double yaw, const Eigen::Vector3d& t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()).toRotationMatrix();
  m.topRightCorner<3, 1>() = t;
  return m;
}

// A straight drive along z at 1 m per frame (camera axes: z forward, y down).
std::vector<Eigen::Matrix4d> straight(int n, double metres_per_frame = 1.0) {
  std::vector<Eigen::Matrix4d> out;
  for (int i = 0; i < n; ++i) out.push_back(pose(0, {0, 0, metres_per_frame * i}));
  return out;
}

}  // namespace

TEST(DriveMetrics, AteOnACircle) {
  // GT: 72 centres on a circle of radius 10 about the origin (x–z plane).
  const int n = 72;
  auto gt = at::empty({n, 3}, at::kDouble);
  for (int i = 0; i < n; ++i) {
    const double a = 2 * M_PI * i / n;
    gt[i][0] = 10 * std::cos(a);
    gt[i][1] = 0;
    gt[i][2] = 10 * std::sin(a);
  }
  // Shifted by (3, 0, 4): unaligned RMSE 5, zero after SE(3) and Sim(3).
  auto r = absolute_trajectory_error(gt + at::tensor({3.0, 0.0, 4.0}, at::kDouble), gt);
  EXPECT_NEAR(r.unaligned, 5.0, 1e-12);
  EXPECT_NEAR(r.se3, 0.0, 1e-9);
  EXPECT_NEAR(r.sim3, 0.0, 1e-9);
  EXPECT_NEAR(r.sim3_scale, 1.0, 1e-12);
  // Twice as large: unaligned RMSE 10 (every point 10 m out); the best rigid fit leaves the two
  // concentric circles 10 m apart; the Sim(3) fit undoes it with scale 1/2.
  r = absolute_trajectory_error(gt * 2, gt);
  EXPECT_NEAR(r.unaligned, 10.0, 1e-12);
  EXPECT_NEAR(r.se3, 10.0, 1e-9);
  EXPECT_NEAR(r.sim3, 0.0, 1e-9);
  EXPECT_NEAR(r.sim3_scale, 0.5, 1e-12);
  EXPECT_EQ(r.poses, n);
  test::expect_error([&] { absolute_trajectory_error(gt, gt.narrow(0, 0, 3)); }, "", "one shape");
}

TEST(DriveMetrics, RpeOfAStraightLineWithAKnownDrift) {
  const int n = 301;
  const auto gt = straight(n);
  const std::vector<double> lengths{10, 20};
  // A scale drift: 2 % too long. The KITTI sub-sequence for ℓ ends at the first frame beyond ℓ, here
  // ℓ + 1 metres on, so t_err = 0.02 (ℓ + 1) / ℓ, and there are n − 1 − ℓ first frames per length.
  auto r = relative_pose_error(straight(n, 1.02), gt, lengths);
  double sum = 0;
  int64_t pairs = 0;
  for (double l : lengths) {
    sum += (n - 1 - l) * 0.02 * (l + 1) / l;
    pairs += static_cast<int64_t>(n - 1 - l);
  }
  EXPECT_EQ(r.pairs, pairs);
  EXPECT_NEAR(r.translation_pct, 100 * sum / pairs, 1e-9);
  EXPECT_NEAR(r.rotation_deg_per_100m, 0.0, 1e-9);
  EXPECT_NEAR(r.per_length.at(10).first, 100 * 0.02 * 11 / 10, 1e-9);
  // A heading drift of 0.001 rad per metre (positions exact): r_err = 0.001 (ℓ + 1) / ℓ rad/m.
  std::vector<Eigen::Matrix4d> drift;
  for (int i = 0; i < n; ++i) drift.push_back(pose(0.001 * i, {0, 0, 1.0 * i}));
  r = relative_pose_error(drift, gt, lengths);
  double rsum = 0;
  for (double l : lengths) rsum += (n - 1 - l) * 0.001 * (l + 1) / l;
  EXPECT_NEAR(r.rotation_deg_per_100m, 100 * rsum / pairs * 180 / M_PI, 1e-9);
  // Exact poses: zero; a drive shorter than every length: NaN, no pairs; step 10 keeps every 10th start.
  r = relative_pose_error(gt, gt, lengths);
  EXPECT_NEAR(r.translation_pct, 0.0, 1e-12);
  r = relative_pose_error(straight(5), straight(5), lengths);
  EXPECT_EQ(r.pairs, 0);
  EXPECT_TRUE(std::isnan(r.translation_pct));
  r = relative_pose_error(straight(n, 1.02), gt, {10}, 10);
  EXPECT_EQ(r.pairs, 29);  // first frames 0, 10, ..., 280 (290 + 11 > 300)
  test::expect_error([&] { relative_pose_error(gt, straight(3), lengths); }, "", "as many");
}

TEST(DriveMetrics, BadOptionsNameTheField) {
  DriveEvalOptions o;
  o.rpe_lengths = {};
  test::expect_error([&] { o.check(); }, "", "rpe_lengths");
  o = DriveEvalOptions{};
  o.block_frames = 0;
  test::expect_error([&] { o.check(); }, "", "block_frames");
  o = DriveEvalOptions{};
  o.max_depth = 0.5;
  test::expect_error([&] { o.check(); }, "", "max_depth");
}

}  // namespace trig::eval
