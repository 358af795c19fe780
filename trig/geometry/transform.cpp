#include "trig/geometry/transform.h"

#include <cmath>

namespace trig::geometry {
namespace {

void check_square(const at::Tensor& m, int64_t n, const char* what) {
  TORCH_CHECK(m.dim() >= 2 && m.size(-1) == n && m.size(-2) == n, what, ": expected [...,", n, ",", n,
              "], got ", m.sizes());
}

// sqrt(max(0, x)) with a zero (not NaN) subgradient at 0, as PyTorch3D's _sqrt_positive_part.
at::Tensor sqrt_positive_part(const at::Tensor& x) {
  auto out = at::zeros_like(x);
  const auto positive = x > 0;
  return out.masked_scatter(positive, x.masked_select(positive).sqrt());
}

}  // namespace

at::Tensor make_transform(const at::Tensor& rotation, const at::Tensor& translation) {
  check_square(rotation, 3, "make_transform rotation");
  TORCH_CHECK(translation.size(-1) == 3, "make_transform: translation must be [...,3], got ", translation.sizes());
  auto batch = rotation.sizes().vec();
  batch.resize(batch.size() - 2);
  std::vector<int64_t> full = batch;
  full.push_back(4);
  full.push_back(4);
  auto out = at::zeros(full, rotation.options());
  out.narrow(-2, 0, 3).narrow(-1, 0, 3).copy_(rotation);
  out.narrow(-2, 0, 3).select(-1, 3).copy_(translation.to(rotation.scalar_type()));
  out.select(-2, 3).select(-1, 3).fill_(1);
  return out;
}

at::Tensor to_homogeneous(const at::Tensor& transform) {
  TORCH_CHECK(transform.dim() >= 2 && transform.size(-1) == 4 && (transform.size(-2) == 3 || transform.size(-2) == 4),
              "to_homogeneous: expected [...,3,4] or [...,4,4], got ", transform.sizes());
  if (transform.size(-2) == 4) return transform;
  return make_transform(transform.narrow(-1, 0, 3), transform.select(-1, 3));
}

at::Tensor rotation_of(const at::Tensor& transform) { return transform.narrow(-2, 0, 3).narrow(-1, 0, 3); }
at::Tensor translation_of(const at::Tensor& transform) { return transform.narrow(-2, 0, 3).select(-1, 3); }

at::Tensor invert_rigid(const at::Tensor& a_from_b) {
  TORCH_CHECK(a_from_b.dim() >= 2 && a_from_b.size(-1) >= 3 && a_from_b.size(-2) >= 3,
              "invert_rigid: expected [...,4,4], [...,3,4] or [...,3,3], got ", a_from_b.sizes());
  if (a_from_b.size(-1) == 3) return a_from_b.transpose(-1, -2);
  const auto rt = rotation_of(a_from_b).transpose(-1, -2);
  const auto t = translation_of(a_from_b).unsqueeze(-1);
  return make_transform(rt, -at::matmul(rt, t).squeeze(-1));
}

at::Tensor transform_points(const at::Tensor& a_from_b, const at::Tensor& points_in_b) {
  TORCH_CHECK(points_in_b.size(-1) == 3, "transform_points: points must be [...,3], got ", points_in_b.sizes());
  const auto r = rotation_of(a_from_b);
  const auto t = translation_of(a_from_b);
  return at::matmul(points_in_b, r.transpose(-1, -2)) + t.unsqueeze(-2);
}

at::Tensor relative_transform(const at::Tensor& a_from_world, const at::Tensor& b_from_world) {
  return at::matmul(to_homogeneous(a_from_world), invert_rigid(to_homogeneous(b_from_world)));
}

at::Tensor quat_xyzw_from_rotation(const at::Tensor& rotation) {
  check_square(rotation, 3, "quat_xyzw_from_rotation");
  auto m = [&](int i, int j) { return rotation.select(-2, i).select(-1, j); };
  const auto m00 = m(0, 0), m01 = m(0, 1), m02 = m(0, 2);
  const auto m10 = m(1, 0), m11 = m(1, 1), m12 = m(1, 2);
  const auto m20 = m(2, 0), m21 = m(2, 1), m22 = m(2, 2);
  // 2|r|, 2|i|, 2|j|, 2|k|
  const auto q_abs = sqrt_positive_part(at::stack(
      {1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22}, -1));
  const auto qa = [&](int c) { return q_abs.select(-1, c); };
  // Row c: the quaternion (r,i,j,k) scaled by 2·q_abs_c, computed from the component c.
  const auto candidates = at::stack(
      {at::stack({qa(0) * qa(0), m21 - m12, m02 - m20, m10 - m01}, -1),
       at::stack({m21 - m12, qa(1) * qa(1), m10 + m01, m02 + m20}, -1),
       at::stack({m02 - m20, m10 + m01, qa(2) * qa(2), m12 + m21}, -1),
       at::stack({m10 - m01, m20 + m02, m21 + m12, qa(3) * qa(3)}, -1)},
      -2);
  // Divide by 2·max(q_abs, 0.1) (PyTorch3D's floor) and keep the best-conditioned candidate.
  const auto scaled = candidates / (2.0 * q_abs.clamp_min(0.1)).unsqueeze(-1);
  auto batch = rotation.sizes().vec();
  batch.resize(batch.size() - 2);
  const auto flat = scaled.reshape({-1, 4, 4});
  const auto best = q_abs.reshape({-1, 4}).argmax(-1).view({-1, 1, 1}).expand({flat.size(0), 1, 4});
  const auto rijk = flat.gather(1, best).squeeze(1);
  auto ijkr = at::cat({rijk.narrow(-1, 1, 3), rijk.narrow(-1, 0, 1)}, -1);
  ijkr = at::where(ijkr.narrow(-1, 3, 1) < 0, -ijkr, ijkr);
  batch.push_back(4);
  return ijkr.reshape(batch);
}

at::Tensor rotation_from_quat_xyzw(const at::Tensor& q) {
  TORCH_CHECK(q.size(-1) == 4, "rotation_from_quat_xyzw: expected [...,4], got ", q.sizes());
  const auto i = q.select(-1, 0), j = q.select(-1, 1), k = q.select(-1, 2), r = q.select(-1, 3);
  const auto two_s = 2.0 / (q * q).sum(-1);
  auto out = at::stack({1 - two_s * (j * j + k * k), two_s * (i * j - k * r), two_s * (i * k + j * r),
                        two_s * (i * j + k * r), 1 - two_s * (i * i + k * k), two_s * (j * k - i * r),
                        two_s * (i * k - j * r), two_s * (j * k + i * r), 1 - two_s * (i * i + j * j)},
                       -1);
  auto shape = q.sizes().vec();
  shape.back() = 3;
  shape.push_back(3);
  return out.reshape(shape);
}

at::Tensor quat_xyzw_to_wxyz(const at::Tensor& q) { return at::cat({q.narrow(-1, 3, 1), q.narrow(-1, 0, 3)}, -1); }
at::Tensor quat_wxyz_to_xyzw(const at::Tensor& q) { return at::cat({q.narrow(-1, 1, 3), q.narrow(-1, 0, 1)}, -1); }
at::Tensor quat_wxyz_from_rotation(const at::Tensor& r) { return quat_xyzw_to_wxyz(quat_xyzw_from_rotation(r)); }
at::Tensor rotation_from_quat_wxyz(const at::Tensor& q) { return rotation_from_quat_xyzw(quat_wxyz_to_xyzw(q)); }

at::Tensor quat_multiply_wxyz(const at::Tensor& a, const at::Tensor& b) {
  const auto aw = a.select(-1, 0), ax = a.select(-1, 1), ay = a.select(-1, 2), az = a.select(-1, 3);
  const auto bw = b.select(-1, 0), bx = b.select(-1, 1), by = b.select(-1, 2), bz = b.select(-1, 3);
  return at::stack({aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                    aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw},
                   -1);
}

at::Tensor rotation_from_axis_angle(const at::Tensor& axis, const at::Tensor& angle) {
  TORCH_CHECK(axis.size(-1) == 3, "rotation_from_axis_angle: axis must be [...,3], got ", axis.sizes());
  const auto half = (angle / 2).unsqueeze(-1);
  const auto xyz = axis / axis.norm(2, -1, true) * half.sin();
  return rotation_from_quat_xyzw(at::cat({xyz, half.cos()}, -1));
}

at::Tensor rotation_angle(const at::Tensor& rotation) {
  check_square(rotation, 3, "rotation_angle");
  const auto trace = rotation.diagonal(0, -2, -1).sum(-1);
  return ((trace - 1) / 2).clamp(-1.0, 1.0).acos();
}

at::Tensor relative_rotation_angle(const at::Tensor& a, const at::Tensor& b) {
  return rotation_angle(at::matmul(a, b.transpose(-1, -2)));
}

const Eigen::Matrix4d& rdf_from_flu_eigen() {
  static const Eigen::Matrix4d m = [] {
    Eigen::Matrix4d r = Eigen::Matrix4d::Zero();
    r(0, 1) = -1;  // right = −left
    r(1, 2) = -1;  // down = −up
    r(2, 0) = 1;   // forward = forward
    r(3, 3) = 1;
    return r;
  }();
  return m;
}

at::Tensor rdf_from_flu() { return to_tensor(rdf_from_flu_eigen()); }
at::Tensor flu_from_rdf() { return to_tensor(rdf_from_flu_eigen().transpose()); }

Eigen::Matrix4d rigid_from_quat_wxyz(const Eigen::Vector4d& q, const Eigen::Vector3d& t) {
  const Eigen::Quaterniond quat(q[0], q[1], q[2], q[3]);
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = quat.normalized().toRotationMatrix();
  m.topRightCorner<3, 1>() = t;
  return m;
}

Eigen::Matrix4d invert_rigid(const Eigen::Matrix4d& a_from_b) {
  Eigen::Matrix4d out = Eigen::Matrix4d::Identity();
  const Eigen::Matrix3d rt = a_from_b.topLeftCorner<3, 3>().transpose();
  out.topLeftCorner<3, 3>() = rt;
  out.topRightCorner<3, 1>() = -rt * a_from_b.topRightCorner<3, 1>();
  return out;
}

bool is_rigid(const Eigen::Matrix4d& m, double tolerance) {
  if (!m.allFinite()) return false;
  const Eigen::Matrix3d r = m.topLeftCorner<3, 3>();
  if ((r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > tolerance) return false;
  if (std::abs(r.determinant() - 1.0) > tolerance) return false;
  const Eigen::RowVector4d bottom = m.row(3);
  return (bottom - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() <= tolerance;
}

at::Tensor to_tensor(const Eigen::Matrix4d& m) {
  auto t = at::empty({4, 4}, at::kDouble);
  auto acc = t.accessor<double, 2>();
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) acc[i][j] = m(i, j);
  return t;
}

Eigen::Matrix4d to_matrix4d(const at::Tensor& t) {
  TORCH_CHECK(t.dim() == 2 && t.size(0) == 4 && t.size(1) == 4, "to_matrix4d: expected [4,4], got ", t.sizes());
  const auto d = t.to(at::kCPU, at::kDouble).contiguous();
  auto acc = d.accessor<double, 2>();
  Eigen::Matrix4d m;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) m(i, j) = acc[i][j];
  return m;
}

}  // namespace trig::geometry
