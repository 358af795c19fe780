#include <gtest/gtest.h>

#include <cmath>

#include "trig/geometry/transform.h"

namespace trig::geometry {
namespace {

const double kS = std::sqrt(0.5);

at::Tensor rot_z90() { return at::tensor({0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0}, at::kDouble).view({3, 3}); }

at::Tensor random_unit_quat_xyzw(int64_t n, uint64_t seed) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  auto q = at::randn({n, 4}, gen, at::kDouble);
  q = q / q.norm(2, -1, true);
  return at::where(q.narrow(-1, 3, 1) < 0, -q, q);
}

at::Tensor random_transforms(int64_t n, uint64_t seed) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed + 1);
  return make_transform(rotation_from_quat_xyzw(random_unit_quat_xyzw(n, seed)), at::randn({n, 3}, gen, at::kDouble));
}

}  // namespace

TEST(Transform, HandComputedInverseAndPointMapping) {
  const auto a_from_b = make_transform(rot_z90(), at::tensor({1.0, 2.0, 3.0}, at::kDouble));
  // x_a = R x_b + t: (1,0,0) -> (0,1,0) + t.
  const auto p = transform_points(a_from_b, at::tensor({1.0, 0.0, 0.0}, at::kDouble).view({1, 3}));
  EXPECT_TRUE(at::allclose(p, at::tensor({1.0, 3.0, 3.0}, at::kDouble).view({1, 3})));
  // Inverse = [Rᵀ, −Rᵀt]: Rᵀ t = (2, −1, 3).
  const auto b_from_a = invert_rigid(a_from_b);
  const auto expected = make_transform(rot_z90().t(), at::tensor({-2.0, 1.0, -3.0}, at::kDouble));
  EXPECT_TRUE(at::allclose(b_from_a, expected));
  EXPECT_TRUE(at::allclose(to_homogeneous(a_from_b.narrow(0, 0, 3)), a_from_b));
}

TEST(Transform, InverseComposeIsIdentityOnRandomTransforms) {
  const auto t = random_transforms(64, 3);
  const auto eye = at::eye(4, at::kDouble).expand({64, 4, 4});
  EXPECT_LT((at::matmul(invert_rigid(t), t) - eye).abs().max().item<double>(), 1e-12);
  EXPECT_LT((at::matmul(t, invert_rigid(t)) - eye).abs().max().item<double>(), 1e-12);
  // relative_transform(a, b) maps b's camera frame into a's: a_from_b · b_from_world = a_from_world.
  const auto a = t.narrow(0, 0, 32), b = t.narrow(0, 32, 32);
  EXPECT_LT((at::matmul(relative_transform(a, b), b) - a).abs().max().item<double>(), 1e-12);
}

TEST(Transform, QuaternionConventions) {
  // 90° about z: wxyz = (c, 0, 0, s), xyzw = (0, 0, s, c).
  const auto q_xyzw = quat_xyzw_from_rotation(rot_z90());
  EXPECT_TRUE(at::allclose(q_xyzw, at::tensor({0.0, 0.0, kS, kS}, at::kDouble)));
  EXPECT_TRUE(at::allclose(quat_wxyz_from_rotation(rot_z90()), at::tensor({kS, 0.0, 0.0, kS}, at::kDouble)));
  EXPECT_TRUE(at::allclose(rotation_from_quat_wxyz(at::tensor({kS, 0.0, 0.0, kS}, at::kDouble)), rot_z90()));
  // Self-normalising: a scaled quaternion gives the same rotation.
  EXPECT_TRUE(at::allclose(rotation_from_quat_xyzw(at::tensor({0.0, 0.0, 3.0, 3.0}, at::kDouble)), rot_z90()));
  // 270° about z has w < 0 as (0,0,sin135,cos135); the standardised form flips the sign.
  const auto r270 = rot_z90().t();
  const auto q = quat_xyzw_from_rotation(r270);
  EXPECT_GE(q[3].item<double>(), 0.0);
  EXPECT_TRUE(at::allclose(q, at::tensor({0.0, 0.0, -kS, kS}, at::kDouble)));
  // 180° about x: w = 0, the best-conditioned candidate is the i row.
  const auto rx180 = at::tensor({1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0}, at::kDouble).view({3, 3});
  const auto q180 = quat_xyzw_from_rotation(rx180);
  EXPECT_NEAR(std::abs(q180[0].item<double>()), 1.0, 1e-12);
  EXPECT_TRUE(at::allclose(rotation_from_quat_xyzw(q180), rx180));
  EXPECT_TRUE(at::allclose(quat_wxyz_to_xyzw(quat_xyzw_to_wxyz(q_xyzw)), q_xyzw));
}

TEST(Transform, QuaternionRoundTripsOnRandomRotations) {
  const auto q = random_unit_quat_xyzw(500, 11);
  const auto r = rotation_from_quat_xyzw(q);
  EXPECT_LT((quat_xyzw_from_rotation(r) - q).abs().max().item<double>(), 1e-9);
  // Orthonormal with det +1.
  const auto eye = at::eye(3, at::kDouble).expand({500, 3, 3});
  EXPECT_LT((at::matmul(r, r.transpose(1, 2)) - eye).abs().max().item<double>(), 1e-12);
  EXPECT_LT((at::linalg_det(r) - 1).abs().max().item<double>(), 1e-12);
  // Batched over two leading dims, float32 too.
  const auto r2 = r.to(at::kFloat).view({25, 20, 3, 3});
  EXPECT_LT((quat_xyzw_from_rotation(r2).view({500, 4}).to(at::kDouble) - q).abs().max().item<double>(), 1e-5);
  // Hamilton product matches the matrix product.
  const auto a = quat_xyzw_to_wxyz(q.narrow(0, 0, 250)), b = quat_xyzw_to_wxyz(q.narrow(0, 250, 250));
  const auto lhs = rotation_from_quat_wxyz(quat_multiply_wxyz(a, b));
  const auto rhs = at::matmul(rotation_from_quat_wxyz(a), rotation_from_quat_wxyz(b));
  EXPECT_LT((lhs - rhs).abs().max().item<double>(), 1e-12);
}

TEST(Transform, AnglesAndAxisAngle) {
  const auto axis = at::tensor({1.0, 2.0, -0.5}, at::kDouble);
  for (double angle : {0.0, 0.3, 1.7, 3.0}) {
    const auto r = rotation_from_axis_angle(axis, at::scalar_tensor(angle, at::kDouble));
    EXPECT_NEAR(rotation_angle(r).item<double>(), angle, 1e-7) << angle;
  }
  EXPECT_NEAR(relative_rotation_angle(rot_z90(), at::eye(3, at::kDouble)).item<double>(), M_PI / 2, 1e-12);
}

TEST(Transform, EgoAxesFluToRdf) {
  const auto m = rdf_from_flu();
  const auto pts = at::tensor({1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0}, at::kDouble).view({3, 3});
  // forward -> +z, left -> −x, up -> −y.
  const auto expected = at::tensor({0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0}, at::kDouble).view({3, 3});
  EXPECT_TRUE(at::allclose(transform_points(m, pts), expected));
  EXPECT_TRUE(at::allclose(at::matmul(flu_from_rdf(), m), at::eye(4, at::kDouble)));
  EXPECT_NEAR(at::linalg_det(rotation_of(m)).item<double>(), 1.0, 1e-12);
}

TEST(Transform, EigenHelpersAgreeWithTorch) {
  const Eigen::Vector4d q(0.8, 0.1, -0.3, 0.5);
  const Eigen::Matrix4d m = rigid_from_quat_wxyz(q, Eigen::Vector3d(1, 2, 3));
  const auto qt = at::tensor({0.8, 0.1, -0.3, 0.5}, at::kDouble);
  EXPECT_TRUE(at::allclose(rotation_of(to_tensor(m)), rotation_from_quat_wxyz(qt)));
  EXPECT_TRUE(is_rigid(m));
  EXPECT_TRUE((invert_rigid(m) * m).isApprox(Eigen::Matrix4d::Identity(), 1e-12));
  EXPECT_TRUE(to_matrix4d(to_tensor(m)).isApprox(m, 0));
  Eigen::Matrix4d reflect = m;
  reflect.col(0) *= -1;
  EXPECT_FALSE(is_rigid(reflect));
  Eigen::Matrix4d scaled = m;
  scaled.topLeftCorner<3, 3>() *= 1.01;
  EXPECT_FALSE(is_rigid(scaled));
  Eigen::Matrix4d nan = m;
  nan(0, 3) = std::nan("");
  EXPECT_FALSE(is_rigid(nan));
  Eigen::Matrix4d bottom = m;
  bottom(3, 0) = 0.5;
  EXPECT_FALSE(is_rigid(bottom));
}

}  // namespace trig::geometry
