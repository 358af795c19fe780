#include "trig/geometry/pose_graph.h"

#include <ceres/ceres.h>
#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <iterator>

#include "trig/core/error.h"
#include "trig/geometry/transform.h"

namespace trig::geometry {
namespace {

// One relative-pose measurement's weighted error (see the header), for Ceres' automatic derivatives;
// `inv_scale` divides the measured translation (1 for an edge that is not scaled).
struct EdgeError {
  EdgeError(const Eigen::Quaterniond& q, const Eigen::Vector3d& t, const std::array<double, 6>& sigma)
      : q_meas(q), t_meas(t) {
    for (int k = 0; k < 6; ++k) weight[k] = 1.0 / sigma[k];
  }
  template <class T>
  void residual(const T* qi_, const T* ti_, const T* qj_, const T* tj_, const T& inv_scale, T* residual) const {
    const Eigen::Map<const Eigen::Quaternion<T>> qi(qi_), qj(qj_);
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> ti(ti_), tj(tj_);
    const Eigen::Quaternion<T> qi_inv = qi.conjugate();
    const Eigen::Quaternion<T> q_rel = qi_inv * qj;
    const Eigen::Matrix<T, 3, 1> t_rel = qi_inv * (tj - ti);
    const Eigen::Quaternion<T> q_meas_inv = q_meas.conjugate().template cast<T>();
    const Eigen::Quaternion<T> dq = q_meas_inv * q_rel;
    // q and −q are one rotation: take the error on the side of the identity.
    const T sign = dq.w() < T(0) ? T(-1) : T(1);
    const Eigen::Matrix<T, 3, 1> dt = q_meas_inv * (t_rel - t_meas.template cast<T>() * inv_scale);
    for (int k = 0; k < 3; ++k) {
      residual[k] = T(2) * sign * dq.vec()[k] * T(weight[k]);
      residual[3 + k] = dt[k] * T(weight[3 + k]);
    }
  }
  template <class T>
  bool operator()(const T* qi, const T* ti, const T* qj, const T* tj, T* r) const {
    residual(qi, ti, qj, tj, T(1), r);
    return true;
  }
  Eigen::Quaterniond q_meas;
  Eigen::Vector3d t_meas;
  double weight[6];
};

// A `scaled` edge: the same error with the measured translation divided by s = exp(log_s).
struct ScaledEdgeError {
  explicit ScaledEdgeError(EdgeError e) : edge(std::move(e)) {}
  template <class T>
  bool operator()(const T* qi, const T* ti, const T* qj, const T* tj, const T* log_s, T* r) const {
    using std::exp;  // ceres::exp for its Jets
    edge.residual(qi, ti, qj, tj, T(exp(-log_s[0])), r);
    return true;
  }
  EdgeError edge;
};

// The quadratic prior on log s: sqrt(H) · (log s − mean).
struct ScalePrior {
  double sqrt_information, mean;
  template <class T>
  bool operator()(const T* log_s, T* r) const {
    r[0] = T(sqrt_information) * (log_s[0] - T(mean));
    return true;
  }
};

EdgeError edge_error(const PoseEdge& e) {
  const Eigen::Quaterniond q(Eigen::Matrix3d(e.from_T_to.topLeftCorner<3, 3>()));
  return EdgeError(q.normalized(), e.from_T_to.topRightCorner<3, 1>(), e.sigma);
}

}  // namespace

struct PoseGraph::State {
  struct Node {
    std::array<double, 4> q;  // Eigen's coefficient order: x, y, z, w
    std::array<double, 3> t;
    bool fixed = false;
  };
  std::map<int64_t, Node> nodes;
  std::vector<PoseEdge> edges;
  // The scale of the scaled edges (estimate_scale): log s, and its quadratic prior H (log s − mean)²,
  // which gathers the prior and the information of every scaled edge forgotten.
  bool estimate_scale = false;
  double log_scale = 0, scale_information = 0, scale_mean = 0;
  // Folds the pairs of a forgotten scaled edge and an unscaled edge between the same two nodes into
  // the prior: marginalising the relative pose they both measure leaves, per axis of translation,
  // r(log s) = (t_scaled·e^(−log s) − t_other) / √(σ_scaled² + σ_other²), whatever the nodes' poses
  // (so nothing the window already fused is counted twice). Linearised at the current estimate,
  // r ≈ r0 + J·δ adds JᵀJ to H and moves the mean to the minimum of the sum.
  void fold_into_scale_prior(const std::vector<PoseEdge>& forgotten);
};

void PoseGraph::State::fold_into_scale_prior(const std::vector<PoseEdge>& forgotten) {
  const double inv_s = std::exp(-log_scale);
  for (const auto& e : forgotten) {
    if (!e.scaled) continue;
    for (const auto& x : forgotten) {
      if (x.scaled || x.from != e.from || x.to != e.to) continue;
      double h = 0, g = 0;
      for (int k = 0; k < 3; ++k) {
        const double sigma = std::hypot(e.sigma[3 + k], x.sigma[3 + k]);
        const double ts = e.from_T_to(k, 3), tx = x.from_T_to(k, 3);
        const double r0 = (ts * inv_s - tx) / sigma, j = -ts * inv_s / sigma;
        h += j * j;
        g += j * r0;
      }
      if (!(h > 0) || !std::isfinite(g)) continue;  // a step of length 0 says nothing of s
      // This pair alone is minimal at log_scale − g/h; the sum of two quadratics is one, with H = H₁ + H₂.
      const double m = log_scale - g / h;
      scale_mean = (scale_information * scale_mean + h * m) / (scale_information + h);
      scale_information += h;
    }
  }
}

PoseGraph::PoseGraph() : state_(std::make_unique<State>()) {}
PoseGraph::~PoseGraph() = default;
PoseGraph::PoseGraph(PoseGraph&&) noexcept = default;
PoseGraph& PoseGraph::operator=(PoseGraph&&) noexcept = default;

void PoseGraph::add_node(int64_t id, const Eigen::Matrix4d& world_from_node, bool fixed) {
  TRIG_CHECK(is_rigid(world_from_node), "", "pose graph", "node ", id, ": the initial pose is not rigid");
  State::Node n;
  const Eigen::Quaterniond q(Eigen::Matrix3d(world_from_node.topLeftCorner<3, 3>()));
  const auto qn = q.normalized();
  n.q = {qn.x(), qn.y(), qn.z(), qn.w()};
  n.t = {world_from_node(0, 3), world_from_node(1, 3), world_from_node(2, 3)};
  n.fixed = fixed;
  state_->nodes[id] = n;
}

void PoseGraph::add_edge(const PoseEdge& edge) {
  TRIG_CHECK(has_node(edge.from) && has_node(edge.to), "", "pose graph", "edge ", edge.from, " -> ", edge.to,
             " names a node that does not exist");
  for (double s : edge.sigma)
    TRIG_CHECK(s > 0 && std::isfinite(s), "", "pose graph", "edge ", edge.from, " -> ", edge.to, ": every sigma must be > 0");
  TRIG_CHECK(is_rigid(edge.from_T_to), "", "pose graph", "edge ", edge.from, " -> ", edge.to, ": the measurement is not rigid");
  state_->edges.push_back(edge);
}

bool PoseGraph::has_node(int64_t id) const { return state_->nodes.count(id) > 0; }

Eigen::Matrix4d PoseGraph::pose(int64_t id) const {
  const auto it = state_->nodes.find(id);
  TRIG_CHECK(it != state_->nodes.end(), "", "pose graph", "no node ", id);
  const auto& n = it->second;
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = Eigen::Quaterniond(n.q[3], n.q[0], n.q[1], n.q[2]).normalized().toRotationMatrix();
  m.topRightCorner<3, 1>() = Eigen::Vector3d(n.t[0], n.t[1], n.t[2]);
  return m;
}

void PoseGraph::set_fixed(int64_t id, bool fixed) {
  TRIG_CHECK(has_node(id), "", "pose graph", "no node ", id);
  state_->nodes[id].fixed = fixed;
}

void PoseGraph::fix_before(int64_t id) {
  for (auto& [k, n] : state_->nodes)
    if (k < id) n.fixed = true;
}

void PoseGraph::forget_before(int64_t id) {
  auto& e = state_->edges;
  const auto forgotten = [&](const PoseEdge& x) { return x.from < id || x.to < id; };
  if (state_->estimate_scale) {
    std::vector<PoseEdge> gone;
    std::copy_if(e.begin(), e.end(), std::back_inserter(gone), forgotten);
    state_->fold_into_scale_prior(gone);
  }
  e.erase(std::remove_if(e.begin(), e.end(), forgotten), e.end());
  for (auto it = state_->nodes.begin(); it != state_->nodes.end();) it = it->first < id ? state_->nodes.erase(it) : std::next(it);
}

void PoseGraph::estimate_scale(double sigma_log) {
  TRIG_CHECK(sigma_log > 0 && std::isfinite(sigma_log), "", "pose graph", "the scale's prior sigma must be > 0, got ", sigma_log);
  TRIG_CHECK(!state_->estimate_scale, "", "pose graph", "estimate_scale is called once");
  state_->estimate_scale = true;
  state_->log_scale = 0;
  state_->scale_mean = 0;
  state_->scale_information = 1.0 / (sigma_log * sigma_log);
}

bool PoseGraph::estimates_scale() const { return state_->estimate_scale; }
double PoseGraph::scale() const { return std::exp(state_->log_scale); }
double PoseGraph::scale_sigma_log() const {
  return state_->estimate_scale ? 1.0 / std::sqrt(state_->scale_information) : 0.0;
}

int64_t PoseGraph::nodes() const { return static_cast<int64_t>(state_->nodes.size()); }
int64_t PoseGraph::edges() const { return static_cast<int64_t>(state_->edges.size()); }

PoseGraphSolve PoseGraph::solve(int64_t max_iterations, int threads) {
  PoseGraphSolve out;
  if (state_->edges.empty()) return out;
  bool any_fixed = false;
  for (const auto& [k, n] : state_->nodes) any_fixed |= n.fixed;
  TRIG_CHECK(any_fixed, "", "pose graph", "no node is fixed: the graph has no gauge");
  ceres::Problem problem;
  double* log_s = &state_->log_scale;
  for (auto& e : state_->edges) {
    auto& a = state_->nodes.at(e.from);
    auto& b = state_->nodes.at(e.to);
    if (e.scaled && state_->estimate_scale) {
      auto* cost = new ceres::AutoDiffCostFunction<ScaledEdgeError, 6, 4, 3, 4, 3, 1>(new ScaledEdgeError(edge_error(e)));
      problem.AddResidualBlock(cost, nullptr, a.q.data(), a.t.data(), b.q.data(), b.t.data(), log_s);
    } else {
      auto* cost = new ceres::AutoDiffCostFunction<EdgeError, 6, 4, 3, 4, 3>(new EdgeError(edge_error(e)));
      problem.AddResidualBlock(cost, nullptr, a.q.data(), a.t.data(), b.q.data(), b.t.data());
    }
  }
  if (state_->estimate_scale && problem.HasParameterBlock(log_s))
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<ScalePrior, 1, 1>(
                                 new ScalePrior{std::sqrt(state_->scale_information), state_->scale_mean}),
                             nullptr, log_s);
  for (auto& [k, n] : state_->nodes) {
    if (!problem.HasParameterBlock(n.q.data())) continue;
    problem.SetManifold(n.q.data(), new ceres::EigenQuaternionManifold);
    if (n.fixed) {
      problem.SetParameterBlockConstant(n.q.data());
      problem.SetParameterBlockConstant(n.t.data());
    }
  }
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  options.max_num_iterations = static_cast<int>(max_iterations);
  options.num_threads = threads;
  options.function_tolerance = 1e-14;
  options.gradient_tolerance = 1e-16;
  options.parameter_tolerance = 1e-14;
  options.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  TRIG_CHECK(summary.IsSolutionUsable(), "", "pose graph", "the solver failed: ", summary.message);
  out.iterations = static_cast<int64_t>(summary.iterations.size());
  out.initial_cost = summary.initial_cost;
  out.final_cost = summary.final_cost;
  out.converged = summary.termination_type == ceres::CONVERGENCE;
  return out;
}

}  // namespace trig::geometry
