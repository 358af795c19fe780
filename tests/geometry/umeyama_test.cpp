#include <ATen/CPUGeneratorImpl.h>
#include <gtest/gtest.h>

#include <cmath>

#include "trig/core/error.h"
#include "trig/geometry/transform.h"
#include "trig/geometry/umeyama.h"

namespace trig::geometry {

TEST(Umeyama, RecoversAKnownSim3) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(21);
  const auto src = 10 * at::randn({200, 3}, gen, at::kDouble);
  const auto r = rotation_from_axis_angle(at::tensor({0.3, -1.0, 0.2}, at::kDouble), at::scalar_tensor(2.1, at::kDouble));
  const auto t = at::tensor({4.0, -2.0, 7.5}, at::kDouble);
  const double s = 2.5;
  const auto dst = s * at::matmul(src, r.t()) + t;
  const auto fit = umeyama_alignment(src, dst);
  EXPECT_NEAR(fit.scale, s, 1e-10);
  EXPECT_LT((fit.rotation - r).abs().max().item<double>(), 1e-10);
  EXPECT_LT((fit.translation - t).abs().max().item<double>(), 1e-9);
  EXPECT_LT((fit.apply(src) - dst).abs().max().item<double>(), 1e-9);
  EXPECT_TRUE(at::allclose(fit.matrix().narrow(0, 0, 3).narrow(1, 0, 3), s * r));
}

TEST(Umeyama, RigidFitAndWeights) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(22);
  const auto src = at::randn({50, 3}, gen, at::kDouble);
  const auto r = rotation_from_axis_angle(at::tensor({0.0, 0.0, 1.0}, at::kDouble), at::scalar_tensor(0.5, at::kDouble));
  auto dst = at::matmul(src, r.t()) + 1.0;
  // Corrupt 10 points; with zero weight they must not matter.
  dst.narrow(0, 0, 10).add_(100.0);
  auto w = at::ones({50}, at::kDouble);
  w.narrow(0, 0, 10).zero_();
  const auto fit = umeyama_alignment(src, dst, w, /*with_scale=*/false);
  EXPECT_DOUBLE_EQ(fit.scale, 1.0);
  EXPECT_LT((fit.rotation - r).abs().max().item<double>(), 1e-10);
  const auto mask_fit = umeyama_alignment(src.to(at::kFloat), dst.to(at::kFloat), w > 0);
  EXPECT_NEAR(mask_fit.scale, 1.0, 1e-5);
}

TEST(Umeyama, ReflectionIsNeverReturned) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(23);
  const auto src = at::randn({30, 3}, gen, at::kDouble);
  auto dst = src.clone();
  dst.select(1, 0).neg_();  // a mirror image: the best rotation must still have det +1
  const auto fit = umeyama_alignment(src, dst);
  EXPECT_NEAR(at::linalg_det(fit.rotation).item<double>(), 1.0, 1e-12);
}

TEST(Umeyama, DegenerateInputsAreRejected) {
  EXPECT_THROW(umeyama_alignment(at::zeros({2, 3}), at::zeros({2, 3})), c10::Error);
  EXPECT_THROW(umeyama_alignment(at::ones({10, 3}), at::ones({10, 3})), c10::Error);
  EXPECT_THROW(umeyama_alignment(at::ones({10, 2}), at::ones({10, 2})), c10::Error);
}

TEST(RobustSim3, IgnoresGrossOutliersAndNamesADegenerateOverlap) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(11);  // seeded: the same points in any suite order
  const auto src = at::rand({500, 3}, gen, at::kDouble) * 10;
  Sim3 t;
  t.scale = 2.5;
  t.rotation = rotation_from_axis_angle(at::tensor({0.0, 0.6, 0.8}, at::kDouble), at::tensor(1.1, at::kDouble)).reshape({3, 3});
  t.translation = at::tensor({1.0, -2.0, 3.0}, at::kDouble);
  auto dst = t.apply(src);
  dst.narrow(0, 0, 40) += 30;  // 8 % outliers
  const auto fit = robust_sim3(src, dst, at::ones({500}, at::kDouble), 8);
  EXPECT_NEAR(fit.transform.scale, 2.5, 1e-9);
  EXPECT_LT((fit.transform.translation - t.translation).abs().max().item<double>(), 1e-8);
  EXPECT_EQ(fit.inliers, 460);
  // A plain (non-robust) Umeyama fit is pulled away by the same outliers: 8 % of the points 30 m off
  // move its translation by metres (its scale by less: the offset is uncorrelated with the points).
  EXPECT_GT((umeyama_alignment(src, dst).translation - t.translation).abs().max().item<double>(), 0.5);
  try {
    robust_sim3(src.narrow(0, 0, 2), dst.narrow(0, 0, 2), {}, 4);
    ADD_FAILURE() << "2 points were fitted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("fewer than 3"), std::string::npos) << e.what();
  }
}

// Gaussian noise of known σ on every inlier plus gross outliers: the robust fit equals the fit on the
// inliers alone (the estimator it approximates) within a fraction of σ, keeps every outlier out, and
// leaves the inliers' weights near 1; its RMS is the noise's (σ√3 for a 3-D residual norm).
TEST(RobustSim3, NoisyInliersAreFittedWithinTheNoiseAndKeepWeightsNearOne) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(5);
  for (const double sigma : {0.01, 0.05, 0.2}) {
    const int64_t n = 2000, n_out = 200;
    const auto src = 10 * at::rand({n, 3}, gen, at::kDouble);
    Sim3 t;
    t.scale = 0.7;
    t.rotation = rotation_from_axis_angle(at::tensor({0.6, 0.0, 0.8}, at::kDouble), at::tensor(0.9, at::kDouble)).reshape({3, 3});
    t.translation = at::tensor({-4.0, 2.0, 1.5}, at::kDouble);
    auto dst = t.apply(src) + sigma * at::randn({n, 3}, gen, at::kDouble);
    // Outliers 20–60 m away in random directions (the last n_out points).
    auto dir = at::randn({n_out, 3}, gen, at::kDouble);
    dir = dir / dir.norm(2, -1, true);
    dst.narrow(0, n - n_out, n_out) += dir * (20 + 40 * at::rand({n_out, 1}, gen, at::kDouble));
    const auto fit = robust_sim3(src, dst, at::ones({n}, at::kDouble), 8);
    const auto ideal = umeyama_alignment(src.narrow(0, 0, n - n_out), dst.narrow(0, 0, n - n_out));
    // Within six standard errors of the noise: rotation and scale σ / (2.89 m · √N) (2.89 m: the per-axis
    // spread of the points), translation σ/√N plus the rotation error over the ~10 m lever arm. The fit
    // on the inliers alone (the estimator the robust one approximates) passes the same bounds.
    const double n_in = static_cast<double>(n - n_out);
    const double rot_tol = 6 * sigma / (2.89 * std::sqrt(n_in)), t_tol = 6 * sigma / std::sqrt(n_in) + 10 * rot_tol;
    for (const auto* f : {&fit.transform, &ideal}) {
      EXPECT_NEAR(f->scale, t.scale, t.scale * rot_tol) << sigma;
      EXPECT_LT((f->rotation - t.rotation).abs().max().item<double>(), rot_tol) << sigma;
      EXPECT_LT((f->translation - t.translation).abs().max().item<double>(), t_tol) << sigma;
    }
    const auto inlier_w = fit.robust_weights.narrow(0, 0, n - n_out);
    EXPECT_EQ(fit.robust_weights.narrow(0, n - n_out, n_out).count_nonzero().item<int64_t>(), 0) << sigma;
    EXPECT_GE(fit.inliers, n - n_out - 5) << sigma;  // a χ₃ residual beyond 4.685σ: p ≈ 3e-4
    EXPECT_GT(inlier_w.mean().item<double>(), 0.7) << sigma;
    // The biweighted RMS of χ₃ residuals at c = 4.685σ is 0.903·σ√3 (by simulation of 10⁶ draws).
    EXPECT_NEAR(fit.rms, 0.903 * sigma * std::sqrt(3.0), 0.06 * sigma * std::sqrt(3.0)) << sigma;
  }
}

}  // namespace trig::geometry
