// The SE(3) pose graph against known answers: exact edges give the ground truth, exact model edges
// undo a drifting odometry, and a linear (pure-translation) chain equals its closed-form weighted
// least-squares solution.

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <Eigen/Geometry>

#include <random>

#include "trig/core/error.h"
#include "trig/geometry/odometry_drift.h"
#include "trig/geometry/pose_graph.h"
#include "trig/geometry/transform.h"

namespace trig::geometry {
namespace {

// A winding, climbing drive of n poses (FLU ego frames), 1–2 m per step.
std::vector<Eigen::Matrix4d> winding_drive(int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Eigen::Matrix4d> out{Eigen::Matrix4d::Identity()};
  for (int i = 1; i < n; ++i) {
    Eigen::Matrix4d step = Eigen::Matrix4d::Identity();
    step.topLeftCorner<3, 3>() = (Eigen::AngleAxisd(0.05 * u(rng), Eigen::Vector3d::UnitZ()) *
                                  Eigen::AngleAxisd(0.01 * u(rng), Eigen::Vector3d::UnitY()) *
                                  Eigen::AngleAxisd(0.01 * u(rng), Eigen::Vector3d::UnitX()))
                                     .toRotationMatrix();
    step.topRightCorner<3, 1>() = Eigen::Vector3d(1.5 + 0.5 * u(rng), 0.1 * u(rng), 0.05 * u(rng));
    out.push_back(out.back() * step);
  }
  return out;
}

PoseEdge edge(int64_t i, int64_t j, const std::vector<Eigen::Matrix4d>& poses, double sigma_r, double sigma_t) {
  PoseEdge e;
  e.from = i;
  e.to = j;
  e.from_T_to = invert_rigid(poses[i]) * poses[j];
  e.sigma = {sigma_r, sigma_r, sigma_r, sigma_t, sigma_t, sigma_t};
  return e;
}

double worst_error(const PoseGraph& g, const std::vector<Eigen::Matrix4d>& gt) {
  double worst = 0;
  for (size_t i = 0; i < gt.size(); ++i) worst = std::max(worst, (g.pose(static_cast<int64_t>(i)) - gt[i]).cwiseAbs().maxCoeff());
  return worst;
}

}  // namespace

TEST(PoseGraph, ExactOdometryAndExactModelEdgesGiveTheGroundTruth) {
  const auto gt = winding_drive(40, 1);
  // Start from a drifted guess: the solver must move every free node back.
  const auto guess = drift_odometry(gt, {5, 2, 3});
  PoseGraph g;
  for (size_t i = 0; i < gt.size(); ++i) g.add_node(static_cast<int64_t>(i), guess[i], i == 0);
  for (int64_t i = 1; i < 40; ++i) {
    g.add_edge(edge(i - 1, i, gt, 0.01, 0.05));   // odometry
    g.add_edge(edge(i - 1, i, gt, 0.002, 0.01));  // model
  }
  const auto s = g.solve(100);
  EXPECT_GT(s.initial_cost, 1.0);
  EXPECT_LT(worst_error(g, gt), 1e-9);
  EXPECT_EQ(g.nodes(), 40);
  EXPECT_EQ(g.edges(), 78);
}

// The odometry drifts (5 %, 0.25 °/100 m) and the model's relative motions are exact: weighted by their
// sigmas, the model edges pull the solution onto the ground truth, far from the odometry's own error.
TEST(PoseGraph, DriftOnlyInTheOdometryWithExactModelEdgesGivesTheGroundTruth) {
  const auto gt = winding_drive(60, 2);
  const auto odo = drift_odometry(gt, {5, 0.25, 0});
  PoseGraph g;
  for (size_t i = 0; i < gt.size(); ++i) g.add_node(static_cast<int64_t>(i), odo[i], i == 0);
  for (int64_t i = 1; i < 60; ++i) {
    g.add_edge(edge(i - 1, i, odo, 0.005, 0.05));  // the drifting odometry
    g.add_edge(edge(i - 1, i, gt, 1e-7, 1e-6));    // an exact model
  }
  g.solve(100);
  double odometry_error = 0;
  for (size_t i = 0; i < gt.size(); ++i) odometry_error = std::max(odometry_error, (odo[i] - gt[i]).topRightCorner<3, 1>().norm());
  EXPECT_GT(odometry_error, 3.0);  // metres
  EXPECT_LT(worst_error(g, gt), 1e-6);
}

// Pure translations along x with identity rotations make the problem linear: x0 fixed at 0, edges
// x_j − x_i = z with σ per edge (consecutive, skip-one and one long edge, all noisy) → the weighted
// least-squares solution x = (AᵀWA)⁻¹AᵀWb of the normal equations, to 1e-9.
TEST(PoseGraph, ALinearChainWithKnownCovariancesEqualsTheClosedFormSolution) {
  const int n = 8;
  std::mt19937_64 rng(4);
  std::normal_distribution<double> noise(0, 0.3);
  struct Meas {
    int i, j;
    double z, sigma;
  };
  std::vector<Meas> meas;
  for (int i = 1; i < n; ++i) meas.push_back({i - 1, i, 2.0 + noise(rng), 0.2});
  for (int i = 2; i < n; ++i) meas.push_back({i - 2, i, 4.0 + noise(rng), 0.5});
  meas.push_back({0, n - 1, 14.0 + noise(rng), 0.1});
  // Closed form over x_1..x_{n-1}.
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(static_cast<int>(meas.size()), n - 1);
  Eigen::VectorXd b(static_cast<int>(meas.size())), w(static_cast<int>(meas.size()));
  for (size_t k = 0; k < meas.size(); ++k) {
    if (meas[k].j > 0) a(static_cast<int>(k), meas[k].j - 1) += 1;
    if (meas[k].i > 0) a(static_cast<int>(k), meas[k].i - 1) -= 1;
    b[static_cast<int>(k)] = meas[k].z;
    w[static_cast<int>(k)] = 1 / (meas[k].sigma * meas[k].sigma);
  }
  const Eigen::VectorXd x = (a.transpose() * w.asDiagonal() * a).ldlt().solve(a.transpose() * w.asDiagonal() * b);
  PoseGraph g;
  for (int i = 0; i < n; ++i) {
    Eigen::Matrix4d p = Eigen::Matrix4d::Identity();
    p(0, 3) = 1.0 * i;  // a poor guess
    g.add_node(i, p, i == 0);
  }
  for (const auto& m : meas) {
    PoseEdge e;
    e.from = m.i;
    e.to = m.j;
    e.from_T_to(0, 3) = m.z;
    e.sigma = {0.01, 0.01, 0.01, m.sigma, m.sigma, m.sigma};
    g.add_edge(e);
  }
  g.solve(100);
  for (int i = 1; i < n; ++i) {
    const auto p = g.pose(i);
    EXPECT_NEAR(p(0, 3), x[i - 1], 1e-9) << i;
    EXPECT_NEAR(p(1, 3), 0.0, 1e-12) << i;
    EXPECT_LT((p.topLeftCorner<3, 3>() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-12) << i;
  }
}

// An odometry that reads every distance 5 % long (a bias: exact up to its scale) and weak but exact
// model edges: with the scale in the state, the graph finds s = 1 ± 0.05 and the ground truth; without
// it, the precise odometry edges win and the solution keeps the odometry's metres of error.
TEST(PoseGraph, AScaleBiasedOdometryIsUndoneAndItsScaleEstimated) {
  const auto gt = winding_drive(60, 6);
  const OdometryDrift drift{5, 0, 1};
  const auto odo = drift_odometry(gt, drift);
  const double s_true = 1 + 0.05 * drift.scale_sign();
  auto solve = [&](bool with_scale) {
    PoseGraph g;
    if (with_scale) g.estimate_scale(10.0);  // a prior that says next to nothing
    for (size_t i = 0; i < gt.size(); ++i) g.add_node(static_cast<int64_t>(i), odo[i], i == 0);
    for (int64_t i = 1; i < 60; ++i) {
      auto o = edge(i - 1, i, odo, 1e-4, 1e-3);  // precise, up to its scale
      o.scaled = true;
      g.add_edge(o);
      g.add_edge(edge(i - 1, i, gt, 0.05, 0.3));  // weak, exact
    }
    g.solve(100);
    return g;
  };
  const auto g = solve(true);
  EXPECT_NEAR(g.scale(), s_true, 1e-6);
  EXPECT_LT(worst_error(g, gt), 1e-4);  // metres over 90 m
  const auto plain = solve(false);
  EXPECT_EQ(plain.scale(), 1.0);
  EXPECT_GT(worst_error(plain, gt), 1.0);  // metres: the bias stays where the scale is not estimated
  PoseGraph bad;
  EXPECT_THROW(bad.estimate_scale(0), Error);
  bad.estimate_scale(0.05);
  EXPECT_THROW(bad.estimate_scale(0.05), Error);
}

// The fixed-lag graph forgets the edges behind its window but not what they said of the scale: a
// 4-timestamp window over 200 steps of a 5 %-long odometry and noisy model edges (0.2 m a step,
// 13 % of the step) estimates s as the whole graph solved at once does. A window that dropped that
// information would know s from its last 4 steps only (± 4 %).
TEST(PoseGraph, FixedLagKeepsTheScaleThatForgottenEdgesGave) {
  const int n = 200, window = 4;
  const auto gt = winding_drive(n, 7);
  const OdometryDrift drift{5, 0, 2};
  const auto odo = drift_odometry(gt, drift);
  const double s_true = 1 + 0.05 * drift.scale_sign();
  std::mt19937_64 rng(8);
  std::normal_distribution<double> noise(0, 0.2);
  std::vector<PoseEdge> model, odometry;
  for (int64_t i = 1; i < n; ++i) {
    auto o = edge(i - 1, i, odo, 1e-4, 0.05 * (invert_rigid(odo[i - 1]) * odo[i]).topRightCorner<3, 1>().norm());
    o.scaled = true;
    odometry.push_back(o);
    auto m = edge(i - 1, i, gt, 0.01, 0.2);
    for (int k = 0; k < 3; ++k) m.from_T_to(k, 3) += noise(rng);
    model.push_back(m);
  }
  PoseGraph batch;
  batch.estimate_scale(0.05);
  for (int64_t i = 0; i < n; ++i) batch.add_node(i, odo[i], i == 0);
  for (int64_t i = 0; i + 1 < n; ++i) {
    batch.add_edge(odometry[i]);
    batch.add_edge(model[i]);
  }
  batch.solve(100);
  PoseGraph lag;
  lag.estimate_scale(0.05);
  lag.add_node(0, odo[0], true);
  for (int64_t i = 1; i < n; ++i) {
    lag.add_node(i, lag.pose(i - 1) * odometry[i - 1].from_T_to);
    lag.add_edge(odometry[i - 1]);
    lag.add_edge(model[i - 1]);
    lag.fix_before(std::max<int64_t>(1, i + 1 - window));
    lag.solve(50);
    lag.forget_before(i - window);
  }
  EXPECT_LE(lag.nodes(), window + 2);
  EXPECT_NEAR(batch.scale(), s_true, 0.01);
  EXPECT_NEAR(lag.scale(), batch.scale(), 0.003);
  EXPECT_LT(lag.scale_sigma_log(), 0.01);  // the prior alone is 0.05
}

TEST(PoseGraph, FixedLagWindowAndBadInputs) {
  const auto gt = winding_drive(20, 5);
  PoseGraph g;
  for (int64_t i = 0; i < 20; ++i) g.add_node(i, gt[i], i == 0);
  for (int64_t i = 1; i < 20; ++i) g.add_edge(edge(i - 1, i, gt, 0.01, 0.1));
  g.forget_before(10);
  EXPECT_EQ(g.nodes(), 10);
  EXPECT_EQ(g.edges(), 9);
  EXPECT_THROW(g.solve(), Error);  // nothing is fixed any more: no gauge
  g.fix_before(11);
  EXPECT_NO_THROW(g.solve());
  PoseEdge bad = edge(10, 11, gt, 0.01, 0.1);
  bad.sigma[4] = 0;
  EXPECT_THROW(g.add_edge(bad), Error);
  EXPECT_THROW(g.add_edge(edge(3, 11, gt, 0.01, 0.1)), Error);  // node 3 was forgotten
}

// The trajectory-prior augmentation: a 6-camera rig driving a straight line at 5 m per timestamp.
// Drifting its clip prior keeps timestamp 0 (the rig) and the rig's relative poses at every
// timestamp, scales camera 0's travel by (1 ± p/100) and turns it by ± h/100 degrees per metre
// travelled, in the ego's yaw: the closed form of the drift model on a line.
TEST(OdometryDrift, DriftsAClipPriorsTrajectoryAndKeepsTheRig) {
  const int64_t T = 4, C = 6;
  // ego_from_cam: OpenCV camera (z forward) yawed by 60° per camera, 1.5 m up.
  std::vector<Eigen::Matrix4d> ego_from_cam;
  Eigen::Matrix3d flu_from_cv;
  flu_from_cv << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  for (int64_t c = 0; c < C; ++c) {
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    m.topLeftCorner<3, 3>() = Eigen::AngleAxisd(c * M_PI / 3, Eigen::Vector3d::UnitZ()).toRotationMatrix() * flu_from_cv;
    m.topRightCorner<3, 1>() = Eigen::Vector3d(0.5 * std::cos(c * M_PI / 3), 0.5 * std::sin(c * M_PI / 3), 1.5);
    ego_from_cam.push_back(m);
  }
  std::vector<at::Tensor> views;
  const Eigen::Matrix4d world_from_ref = ego_from_cam[0];
  for (int64_t t = 0; t < T; ++t) {
    Eigen::Matrix4d world_from_ego = Eigen::Matrix4d::Identity();
    world_from_ego(0, 3) = 5.0 * t;
    for (int64_t c = 0; c < C; ++c)
      views.push_back(to_tensor(Eigen::Matrix4d(invert_rigid(Eigen::Matrix4d(world_from_ego * ego_from_cam[c])) * world_from_ref)));
  }
  const auto cam_from_ref = at::stack(views).view({T, C, 4, 4});
  OdometryDrift drift;
  EXPECT_TRUE(at::equal(drift_cam_from_ref(cam_from_ref, to_tensor(ego_from_cam[0]), drift), cam_from_ref));  // exact: unchanged
  drift.scale_pct = 4;
  drift.heading_deg_per_100m = 2;
  drift.seed = 7;
  const auto drifted = drift_cam_from_ref(cam_from_ref, to_tensor(ego_from_cam[0]), drift);
  ASSERT_EQ(drifted.sizes(), cam_from_ref.sizes());
  EXPECT_LT((drifted[0] - cam_from_ref[0]).abs().max().item<double>(), 1e-12);  // the rig at t = 0
  const double k = 1 + drift.scale_sign() * 0.04, yaw_per_step = drift.heading_sign() * 0.02 * 5.0 * M_PI / 180.0;
  Eigen::Matrix4d ego = Eigen::Matrix4d::Identity();  // the drifted ego in the t = 0 ego frame
  for (int64_t t = 0; t < T; ++t) {
    if (t > 0) {
      Eigen::Matrix4d step = Eigen::Matrix4d::Identity();
      step(0, 3) = 5.0 * k;
      Eigen::Matrix4d yaw = Eigen::Matrix4d::Identity();
      yaw.topLeftCorner<3, 3>() = Eigen::AngleAxisd(yaw_per_step, Eigen::Vector3d::UnitZ()).toRotationMatrix();
      ego = ego * step * yaw;
    }
    for (int64_t c = 0; c < C; ++c) {
      // ref_from_cam' = cam0_from_ego0 · ego0_from_ego'_t · ego_from_cam[c]
      const Eigen::Matrix4d expected = invert_rigid(ego_from_cam[0]) * ego * ego_from_cam[c];
      EXPECT_LT((invert_rigid(to_matrix4d(drifted[t][c])) - expected).cwiseAbs().maxCoeff(), 1e-9) << t << "," << c;
      // The rig moves with its ego: camera c relative to camera 0 of the same timestamp is unchanged.
      const auto rel = at::matmul(drifted[t][c], invert_rigid(drifted[t][0]));
      EXPECT_LT((rel - at::matmul(cam_from_ref[t][c], invert_rigid(cam_from_ref[t][0]))).abs().max().item<double>(), 1e-9);
    }
  }
  // The drift moved the last timestamp by the stated amount: 15 m · p/100 along the road, at least.
  EXPECT_GT((invert_rigid(drifted[T - 1][0]) - invert_rigid(cam_from_ref[T - 1][0])).abs().max().item<double>(), 0.5);
  EXPECT_THROW(drift_cam_from_ref(cam_from_ref[0], to_tensor(ego_from_cam[0]), drift), Error);
}

}  // namespace trig::geometry
