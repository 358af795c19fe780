#include <gtest/gtest.h>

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

}  // namespace trig::geometry
