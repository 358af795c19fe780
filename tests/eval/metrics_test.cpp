// Metrics against brute force and hand-computed values.

#include <gtest/gtest.h>

#include <ATen/ATen.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>

#include "trig/eval/metrics.h"
#include "trig/geometry/transform.h"
#include "trig/geometry/umeyama.h"

namespace trig::eval {
namespace {

constexpr double kPi = 3.14159265358979323846;
const double kNaN = std::numeric_limits<double>::quiet_NaN();

// O(N·M) nearest-neighbour mean distance.
double brute_mean_nn(const at::Tensor& q, const at::Tensor& r) {
  const auto qa = q.to(at::kDouble).contiguous(), ra = r.to(at::kDouble).contiguous();
  const double* a = qa.data_ptr<double>();
  const double* b = ra.data_ptr<double>();
  double sum = 0;
  for (int64_t i = 0; i < q.size(0); ++i) {
    double best = std::numeric_limits<double>::infinity();
    for (int64_t j = 0; j < r.size(0); ++j) {
      const double dx = a[3 * i] - b[3 * j], dy = a[3 * i + 1] - b[3 * j + 1], dz = a[3 * i + 2] - b[3 * j + 2];
      best = std::min(best, dx * dx + dy * dy + dz * dz);
    }
    sum += std::sqrt(best);
  }
  return sum / static_cast<double>(q.size(0));
}

TEST(AccComp, MatchesBruteForceOnRandomClouds) {
  at::manual_seed(3);
  for (int trial = 0; trial < 3; ++trial) {
    const auto pred = at::randn({1500 + 300 * trial, 3}) * 10.0;
    const auto gt = at::rand({2100, 3}) * 20.0 - 10.0;
    const auto m = accuracy_completeness(pred, gt, 1);
    EXPECT_NEAR(m.accuracy, brute_mean_nn(pred, gt), 1e-5);
    EXPECT_NEAR(m.completeness, brute_mean_nn(gt, pred), 1e-5);
    // Bitwise identical on any thread count.
    for (int threads : {2, 3, 7}) {
      const auto t = accuracy_completeness(pred, gt, threads);
      EXPECT_EQ(t.accuracy, m.accuracy) << threads;
      EXPECT_EQ(t.completeness, m.completeness) << threads;
    }
  }
}

TEST(AccComp, KnownSmallCase) {
  // pred {(0,0,0), (3,0,0)}, gt {(0,0,1)}: Acc = (1 + √10)/2, Comp = 1.
  const auto pred = at::tensor({0.0, 0.0, 0.0, 3.0, 0.0, 0.0}).view({2, 3});
  const auto gt = at::tensor({0.0, 0.0, 1.0}).view({1, 3});
  const auto m = accuracy_completeness(pred, gt);
  EXPECT_NEAR(m.accuracy, (1.0 + std::sqrt(10.0)) / 2.0, 1e-7);
  EXPECT_NEAR(m.completeness, 1.0, 1e-7);
  EXPECT_DOUBLE_EQ(accuracy_completeness(pred, pred).accuracy, 0.0);
}

TEST(AccComp, EmptyIsNaN) {
  const auto m = accuracy_completeness(at::zeros({0, 3}), at::ones({4, 3}));
  EXPECT_TRUE(std::isnan(m.accuracy));
  EXPECT_TRUE(std::isnan(m.completeness));
  EXPECT_THROW(nearest_distances(at::zeros({4, 2}), at::zeros({4, 3})), c10::Error);
}

TEST(DepthMetrics, HandComputed) {
  // p/g = 2 and 1.1: AbsRel = (1 + 0.1)/2, δ = 1/2; masked-out pixel ignored.
  const auto p = at::tensor({2.0, 1.1, 50.0});
  const auto g = at::tensor({1.0, 1.0, 1.0});
  const auto mask = at::tensor({1, 1, 0}).to(at::kBool);
  const auto m = depth_metrics(p, g, mask);
  EXPECT_NEAR(m.abs_rel, 0.55, 1e-12);
  EXPECT_NEAR(m.delta, 0.5, 1e-12);
  EXPECT_EQ(m.count, 2);
  // δ uses max(p/g, g/p): 0.7 → 1/0.7 = 1.43 fails, 0.9 passes.
  const auto d = depth_metrics(at::tensor({0.7, 0.9}), at::tensor({1.0, 1.0}));
  EXPECT_NEAR(d.delta, 0.5, 1e-12);
  EXPECT_NEAR(d.abs_rel, 0.2, 1e-12);
  EXPECT_TRUE(std::isnan(depth_metrics(p, g, at::zeros({3}, at::kBool)).abs_rel));
}

TEST(PoseAuc, ConstructedErrorSets) {
  EXPECT_DOUBLE_EQ(pose_auc({0.0, 0.2, 0.99}, 30), 100.0);
  EXPECT_DOUBLE_EQ(pose_auc({45.0, 90.0}, 30), 0.0);
  // {0.5, 2.5, 40} at τ=5: cumulative 1/3, 1/3, 2/3, 2/3, 2/3 → mean 8/15.
  EXPECT_NEAR(pose_auc({0.5, 2.5, 40.0}, 5), 100.0 * 8.0 / 15.0, 1e-12);
  // The last bin is closed (np.histogram): e = τ counts only in the last cumulative value.
  EXPECT_NEAR(pose_auc({5.0}, 5), 20.0, 1e-12);
  EXPECT_NEAR(pose_auc({10.0}, 10), 10.0, 1e-12);
  // Uniform errors k + 0.5, k = 0..29, at τ=30: cumulative k/30 → mean (1+…+30)/900 = 31/60.
  std::vector<double> uniform;
  for (int k = 0; k < 30; ++k) uniform.push_back(k + 0.5);
  EXPECT_NEAR(pose_auc(uniform, 30), 100.0 * 31.0 / 60.0, 1e-10);
  // A NaN pair counts and never passes.
  EXPECT_NEAR(pose_auc({0.0, kNaN}, 5), 50.0, 1e-12);
  EXPECT_TRUE(std::isnan(pose_auc({}, 30)));
  EXPECT_NEAR(accuracy_below({1.0, 2.0, 3.0, 40.0}, 3.0), 50.0, 1e-12);
  const auto curve = accuracy_curve({0.5, 2.5}, 3);
  ASSERT_EQ(curve.size(), 4u);
  EXPECT_DOUBLE_EQ(curve[0], 0.0);
  EXPECT_DOUBLE_EQ(curve[1], 50.0);
  EXPECT_DOUBLE_EQ(curve[3], 100.0);
}

at::Tensor pose(double yaw_deg, double tx, double ty, double tz) {
  const auto r = geometry::rotation_from_axis_angle(at::tensor({0.0, 1.0, 0.0}, at::kDouble),
                                                    at::tensor(yaw_deg * kPi / 180.0, at::kDouble)).reshape({3, 3});
  return geometry::make_transform(r, at::tensor({tx, ty, tz}, at::kDouble));
}

TEST(RelativePose, HandComputedErrors) {
  // Three frames driving along z; the prediction rotates frame 1's body by 2.5° about y.
  const auto gt = at::stack({pose(0, 0, 0, 0), pose(0, 0, 0, -5), pose(0, 0, 0, -10)});
  auto pred = gt.clone();
  pred[1] = at::matmul(pose(2.5, 0, 0, 0), gt[1]);
  const auto e = relative_pose_errors(pred, gt);
  ASSERT_EQ(e.size(), 3u);
  // (0,1): P0·P1⁻¹·Rᵀ → rotation 2.5°, translation unchanged; (0,2): exact; (1,2): R·(P1P2⁻¹) → both 2.5°.
  EXPECT_NEAR(e.rotation_deg[0], 2.5, 1e-9);
  EXPECT_NEAR(e.translation_deg[0], 0.0, 1e-6);
  EXPECT_NEAR(e.rotation_deg[1], 0.0, 1e-6);
  EXPECT_NEAR(e.translation_deg[1], 0.0, 1e-6);
  EXPECT_NEAR(e.rotation_deg[2], 2.5, 1e-9);
  EXPECT_NEAR(e.translation_deg[2], 2.5, 1e-9);
  // max errors {2.5, 0, 2.5}: AUC@5 cumulative 1/3, 1/3, 1, 1, 1 → 11/15; AUC@30 (2/3 + 28)/30.
  EXPECT_NEAR(pose_auc(e.max_deg(), 5), 100.0 * 11.0 / 15.0, 1e-9);
  EXPECT_NEAR(pose_auc(e.max_deg(), 30), 100.0 * (2.0 / 3.0 + 28.0) / 30.0, 1e-9);
  // Only frames {0, 2}: one exact pair.
  EXPECT_DOUBLE_EQ(pose_auc(relative_pose_errors(pred, gt, {0, 2}).max_deg(), 30), 100.0);
}

TEST(RelativePose, TranslationDirectionEdgeCases) {
  const auto x = at::tensor({1.0, 0.0, 0.0}, at::kDouble);
  EXPECT_NEAR(translation_direction_error_deg(-x, x), 0.0, 1e-9);  // sign folded
  EXPECT_NEAR(translation_direction_error_deg(at::tensor({1.0, 1.0, 0.0}, at::kDouble), x), 45.0, 1e-9);
  EXPECT_NEAR(translation_direction_error_deg(at::tensor({1.0, -1.0, 0.0}, at::kDouble) * -3, x), 45.0, 1e-9);
  EXPECT_DOUBLE_EQ(translation_direction_error_deg(at::zeros({3}, at::kDouble), at::zeros({3}, at::kDouble)), 0.0);
  EXPECT_DOUBLE_EQ(translation_direction_error_deg(at::zeros({3}, at::kDouble), x), 90.0);
  const auto r = geometry::rotation_from_axis_angle(at::tensor({0.0, 0.0, 1.0}, at::kDouble),
                                                    at::tensor(30.0 * kPi / 180.0, at::kDouble)).reshape({3, 3});
  EXPECT_NEAR(rotation_error_deg(r, at::eye(3, at::kDouble)), 30.0, 1e-9);
  EXPECT_NEAR(rotation_error_deg(r, r), 0.0, 1e-12);
}

TEST(Umeyama, RecoversKnownSim3NoiseFree) {
  at::manual_seed(5);
  const auto src = at::randn({200, 3}, at::kDouble) * 5.0;
  const auto r = geometry::rotation_from_axis_angle(at::tensor({0.3, -0.5, 0.8}, at::kDouble) / std::sqrt(0.98),
                                                    at::tensor(0.7, at::kDouble)).reshape({3, 3});
  const auto t = at::tensor({1.5, -2.0, 30.0}, at::kDouble);
  const double s = 1.7;
  const auto dst = s * at::matmul(src, r.t()) + t;
  const auto sim = geometry::umeyama_alignment(src, dst);
  EXPECT_NEAR(sim.scale, s, 1e-9);
  EXPECT_LT((sim.rotation - r).abs().max().item<double>(), 1e-9);
  EXPECT_LT((sim.translation - t).abs().max().item<double>(), 1e-8);
  // Aligned points then score Acc = Comp = 0.
  const auto m = accuracy_completeness(sim.apply(src), dst);
  EXPECT_LT(m.accuracy, 1e-5);
  EXPECT_LT(m.completeness, 1e-5);
}

}  // namespace
}  // namespace trig::eval

namespace trig::eval {
namespace {
// The 1M × 1M timing of docs/benchmarks.md (not part of the suite):
//   trig_eval_tests --gtest_also_run_disabled_tests --gtest_filter='*DISABLED_AccCompMillion*'
TEST(Benchmark, DISABLED_AccCompMillion) {
  at::manual_seed(0);
  const auto pred = at::rand({1000000, 3}) * 100.0;
  const auto gt = at::rand({1000000, 3}) * 100.0;
  for (int threads : {1, 2}) {
    const auto t0 = std::chrono::steady_clock::now();
    const auto m = accuracy_completeness(pred, gt, threads);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("Acc/Comp 1M x 1M, %d thread(s): %.2f s (acc %.4f comp %.4f)\n", threads, s, m.accuracy, m.completeness);
  }
}
}  // namespace
}  // namespace trig::eval
