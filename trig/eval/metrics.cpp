#include "trig/eval/metrics.h"

#include <nanoflann.hpp>

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <limits>
#include <thread>

#include "trig/core/runtime.h"
#include "trig/geometry/transform.h"

namespace trig::eval {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPi = 3.14159265358979323846;

// nanoflann's dataset interface over a contiguous float [M,3] buffer.
struct PointCloud {
  const float* data = nullptr;
  size_t count = 0;
  size_t kdtree_get_point_count() const { return count; }
  float kdtree_get_pt(size_t i, size_t dim) const { return data[3 * i + dim]; }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const {
    return false;
  }
};
using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, PointCloud>, PointCloud, 3, uint32_t>;

at::Tensor as_points(const at::Tensor& p, const char* what) {
  TORCH_CHECK(p.dim() == 2 && p.size(1) == 3, what, " must be [N,3], got ", p.sizes());
  return p.to(at::kCPU, at::kFloat).contiguous();
}

Eigen::Matrix4d matrix_at(const at::Tensor& poses, int64_t i) {
  const auto m = poses[i].to(at::kCPU, at::kDouble).contiguous();
  const double* d = m.data_ptr<double>();
  Eigen::Matrix4d out;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) out(r, c) = d[4 * r + c];
  return out;
}

double rotation_error_deg_eigen(const Eigen::Matrix3d& r_pred, const Eigen::Matrix3d& r_gt) {
  const Eigen::Matrix3d r = r_pred * r_gt.transpose();
  // atan2 of (sin, cos) of the angle: stable near 0 and π, unlike acos((tr − 1)/2).
  const double s = 0.5 * std::sqrt(std::pow(r(2, 1) - r(1, 2), 2) + std::pow(r(0, 2) - r(2, 0), 2) +
                                   std::pow(r(1, 0) - r(0, 1), 2));
  const double c = 0.5 * (r.trace() - 1.0);
  return std::atan2(s, c) * 180.0 / kPi;
}

double translation_error_deg_eigen(const Eigen::Vector3d& t_pred, const Eigen::Vector3d& t_gt, double zero) {
  const double np = t_pred.norm(), ng = t_gt.norm();
  if (!std::isfinite(np) || !std::isfinite(ng)) return kNaN;
  if (np < zero && ng < zero) return 0.0;
  if (np < zero || ng < zero) return 90.0;
  const double c = std::clamp(t_pred.dot(t_gt) / (np * ng), -1.0, 1.0);
  const double e = std::acos(c) * 180.0 / kPi;
  return std::min(e, 180.0 - e);
}

}  // namespace

at::Tensor nearest_distances(const at::Tensor& queries_in, const at::Tensor& reference_in, int threads) {
  const auto queries = as_points(queries_in, "nearest_distances: queries");
  const auto reference = as_points(reference_in, "nearest_distances: reference");
  const int64_t n = queries.size(0), m = reference.size(0);
  auto out = at::empty({n}, at::kDouble);
  double* dist = out.data_ptr<double>();
  if (n == 0) return out;
  if (m == 0) {
    out.fill_(std::numeric_limits<double>::infinity());
    return out;
  }
  PointCloud cloud{reference.data_ptr<float>(), static_cast<size_t>(m)};
  KdTree tree(3, cloud, nanoflann::KDTreeSingleIndexAdaptorParams(16));
  tree.buildIndex();
  const float* q = queries.data_ptr<float>();
  const float* ref = reference.data_ptr<float>();
  auto work = [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      uint32_t index = 0;
      float d2 = 0;
      tree.knnSearch(q + 3 * i, 1, &index, &d2);
      // Recompute the distance of the found neighbour in double precision.
      const double dx = static_cast<double>(q[3 * i]) - ref[3 * index];
      const double dy = static_cast<double>(q[3 * i + 1]) - ref[3 * index + 1];
      const double dz = static_cast<double>(q[3 * i + 2]) - ref[3 * index + 2];
      dist[i] = std::sqrt(dx * dx + dy * dy + dz * dz);
    }
  };
  int64_t workers = threads > 0 ? threads : hardware_threads();
  workers = std::max<int64_t>(1, std::min<int64_t>(workers, n / 1024 + 1));
  if (workers == 1) {
    work(0, n);
    return out;
  }
  std::vector<std::thread> pool;
  const int64_t chunk = (n + workers - 1) / workers;
  for (int64_t w = 0; w < workers; ++w) {
    const int64_t begin = w * chunk, end = std::min(n, begin + chunk);
    if (begin < end) pool.emplace_back(work, begin, end);
  }
  for (auto& t : pool) t.join();
  return out;
}

AccComp accuracy_completeness(const at::Tensor& predicted, const at::Tensor& ground_truth, int threads) {
  AccComp out;
  if (predicted.size(0) == 0 || ground_truth.size(0) == 0) {
    out.accuracy = out.completeness = kNaN;
    return out;
  }
  // Sequential sums over per-query slots: independent of the thread count.
  const auto acc = nearest_distances(predicted, ground_truth, threads);
  const auto comp = nearest_distances(ground_truth, predicted, threads);
  auto mean = [](const at::Tensor& d) {
    const double* p = d.data_ptr<double>();
    double s = 0;
    for (int64_t i = 0; i < d.size(0); ++i) s += p[i];
    return s / static_cast<double>(d.size(0));
  };
  out.accuracy = mean(acc);
  out.completeness = mean(comp);
  return out;
}

DepthMetrics depth_metrics(const at::Tensor& predicted, const at::Tensor& ground_truth, const at::Tensor& mask,
                           double delta_threshold) {
  TORCH_CHECK(predicted.sizes() == ground_truth.sizes(), "depth_metrics: predicted ", predicted.sizes(),
              " and ground truth ", ground_truth.sizes(), " differ in shape");
  auto p = predicted.to(at::kCPU, at::kDouble).reshape({-1});
  auto g = ground_truth.to(at::kCPU, at::kDouble).reshape({-1});
  if (mask.defined()) {
    TORCH_CHECK(mask.sizes() == predicted.sizes(), "depth_metrics: mask ", mask.sizes(), " has the wrong shape");
    const auto m = mask.to(at::kCPU, at::kBool).reshape({-1});
    p = p.masked_select(m);
    g = g.masked_select(m);
  }
  DepthMetrics out;
  out.count = p.numel();
  if (out.count == 0) {
    out.abs_rel = out.delta = kNaN;
    return out;
  }
  // DVGT clamps both at 1e-6 before the ratios.
  p = p.clamp_min(1e-6);
  g = g.clamp_min(1e-6);
  out.abs_rel = ((p - g).abs() / g).mean().item<double>();
  out.delta = (at::maximum(p / g, g / p) < delta_threshold).to(at::kDouble).mean().item<double>();
  return out;
}

std::vector<double> PairErrors::max_deg() const {
  std::vector<double> out(rotation_deg.size());
  for (size_t i = 0; i < out.size(); ++i) {
    const double r = rotation_deg[i], t = translation_deg[i];
    out[i] = (std::isnan(r) || std::isnan(t)) ? kNaN : std::max(r, t);
  }
  return out;
}

double rotation_error_deg(const at::Tensor& r_pred, const at::Tensor& r_gt) {
  TORCH_CHECK(r_pred.numel() == 9 && r_gt.numel() == 9, "rotation_error_deg: expected 3x3 rotations");
  auto to3 = [](const at::Tensor& r) {
    const auto m = r.to(at::kCPU, at::kDouble).contiguous();
    const double* d = m.data_ptr<double>();
    Eigen::Matrix3d out;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) out(i, j) = d[3 * i + j];
    return out;
  };
  return rotation_error_deg_eigen(to3(r_pred), to3(r_gt));
}

double translation_direction_error_deg(const at::Tensor& t_pred, const at::Tensor& t_gt, double zero_translation) {
  const auto a = t_pred.to(at::kCPU, at::kDouble).contiguous(), b = t_gt.to(at::kCPU, at::kDouble).contiguous();
  TORCH_CHECK(a.numel() == 3 && b.numel() == 3, "translation_direction_error_deg: expected 3-vectors");
  const Eigen::Vector3d va(a.data_ptr<double>()), vb(b.data_ptr<double>());
  return translation_error_deg_eigen(va, vb, zero_translation);
}

PairErrors relative_pose_errors(const at::Tensor& pred_from_world, const at::Tensor& gt_from_world,
                                const std::vector<int64_t>& frames_in, double zero_translation) {
  TORCH_CHECK(pred_from_world.dim() == 3 && pred_from_world.size(1) == 4 && pred_from_world.size(2) == 4 &&
                  gt_from_world.sizes() == pred_from_world.sizes(),
              "relative_pose_errors: poses must both be [N,4,4], got ", pred_from_world.sizes(), " and ",
              gt_from_world.sizes());
  std::vector<int64_t> frames = frames_in;
  if (frames.empty())
    for (int64_t i = 0; i < pred_from_world.size(0); ++i) frames.push_back(i);
  std::vector<Eigen::Matrix4d> pred, gt;
  for (int64_t f : frames) {
    TORCH_CHECK(f >= 0 && f < pred_from_world.size(0), "relative_pose_errors: frame ", f, " out of range");
    pred.push_back(matrix_at(pred_from_world, f));
    gt.push_back(matrix_at(gt_from_world, f));
  }
  PairErrors out;
  for (size_t i = 0; i < frames.size(); ++i) {
    for (size_t j = i + 1; j < frames.size(); ++j) {
      // i_from_j = P_i · P_j⁻¹ (DVGT auc_pose_metrics: world→camera poses).
      const Eigen::Matrix4d rel_p = pred[i] * geometry::invert_rigid(pred[j]);
      const Eigen::Matrix4d rel_g = gt[i] * geometry::invert_rigid(gt[j]);
      out.rotation_deg.push_back(rotation_error_deg_eigen(rel_p.topLeftCorner<3, 3>(), rel_g.topLeftCorner<3, 3>()));
      out.translation_deg.push_back(translation_error_deg_eigen(rel_p.topRightCorner<3, 1>(),
                                                                rel_g.topRightCorner<3, 1>(), zero_translation));
      out.translation_error.push_back((rel_p.topRightCorner<3, 1>() - rel_g.topRightCorner<3, 1>()).norm());
      out.pred_translation.push_back(rel_p.topRightCorner<3, 1>().norm());
      out.gt_translation.push_back(rel_g.topRightCorner<3, 1>().norm());
    }
  }
  return out;
}

double pose_auc(const std::vector<double>& errors, int64_t max_threshold) {
  TORCH_CHECK(max_threshold >= 1, "pose_auc: the threshold must be >= 1 degree");
  if (errors.empty()) return kNaN;
  // np.histogram(errors, bins=np.arange(τ+1)): bins [k, k+1) for k < τ−1, the last [τ−1, τ] closed;
  // NaN is in no bin but counts in the number of pairs.
  std::vector<double> hist(static_cast<size_t>(max_threshold), 0.0);
  for (double e : errors) {
    if (!(e >= 0.0) || e > static_cast<double>(max_threshold)) continue;
    int64_t k = static_cast<int64_t>(std::floor(e));
    if (k >= max_threshold) k = max_threshold - 1;  // e == τ falls in the closed last bin
    hist[static_cast<size_t>(k)] += 1.0;
  }
  double cumulative = 0, total = 0;
  for (double h : hist) {
    cumulative += h / static_cast<double>(errors.size());
    total += cumulative;
  }
  return 100.0 * total / static_cast<double>(max_threshold);
}

double accuracy_below(const std::vector<double>& errors, double threshold) {
  if (errors.empty()) return kNaN;
  int64_t n = 0;
  for (double e : errors) n += (e < threshold) ? 1 : 0;
  return 100.0 * static_cast<double>(n) / static_cast<double>(errors.size());
}

std::vector<double> accuracy_curve(const std::vector<double>& errors, int64_t max_threshold) {
  std::vector<double> out;
  for (int64_t k = 0; k <= max_threshold; ++k) out.push_back(accuracy_below(errors, static_cast<double>(k)));
  return out;
}

}  // namespace trig::eval
