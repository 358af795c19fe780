#pragma once
// A pose graph over SE(3) (docs/streaming.md, "Drifting odometry"): nodes are world_from_node poses,
// edges relative-pose measurements node_i_from_node_j with a diagonal information (1/σ² per axis of the
// error: rotation vector in radians, then translation in metres). Solved by Ceres (the solver COLMAP
// uses) with each node's rotation on the quaternion manifold; the error of an edge is
//   e = [ 2·vec(q_meas⁻¹ · q_i⁻¹ q_j) , R_meas^T (R_i^T (t_j − t_i) − t_meas) ],
// the first-order rotation and translation residuals of meas⁻¹ · (world_from_i⁻¹ · world_from_j).
//
// Fixed-lag use (the stream): nodes before the window are held constant, so each solve is bounded by
// the window, and forget_before() drops what no edge of the window needs (memory flat in the drive).
//
// An odometry that over- or under-reads distance by a constant factor s (a wheel radius off by a few
// per cent) is a bias, not noise: no σ makes its edges average out. estimate_scale() adds s to the
// state (as log s, with a Gaussian prior), and the edges marked `scaled` measure s × the true
// translation, so every other edge (the model's) tells the graph what s is. When forget_before() drops
// a scaled edge and an unscaled one between the same two nodes, what the pair says of log s (the
// relative pose both measure marginalised out) is kept as a quadratic prior, linearised at the current
// estimate: the scale keeps what the whole drive said of it while the graph stays bounded.

#include <Eigen/Core>

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <vector>

namespace trig::geometry {

struct PoseEdge {
  int64_t from = 0, to = 0;
  Eigen::Matrix4d from_T_to = Eigen::Matrix4d::Identity();  // the measured node_from_from_node_to
  std::array<double, 6> sigma{};  // per axis: rotation (rad) ×3, translation (m) ×3; > 0
  bool scaled = false;  // the translation reads s × the true one (estimate_scale; s = 1 without it)
};

struct PoseGraphSolve {
  int64_t iterations = 0;
  double initial_cost = 0, final_cost = 0;
  bool converged = false;
};

class PoseGraph {
 public:
  PoseGraph();
  ~PoseGraph();
  PoseGraph(PoseGraph&&) noexcept;
  PoseGraph& operator=(PoseGraph&&) noexcept;

  // A node with its initial guess; `fixed` holds it constant (the gauge: at least one node is fixed).
  void add_node(int64_t id, const Eigen::Matrix4d& world_from_node, bool fixed = false);
  void add_edge(const PoseEdge& edge);  // both nodes must exist; sigma > 0 (trig::Error otherwise)
  bool has_node(int64_t id) const;
  Eigen::Matrix4d pose(int64_t id) const;
  void set_fixed(int64_t id, bool fixed);
  // Holds every node with id < `id` constant (the fixed-lag window starts at `id`).
  void fix_before(int64_t id);
  // Removes nodes with id < `id` and the edges that touch them (the graph stays bounded).
  void forget_before(int64_t id);
  int64_t nodes() const;
  int64_t edges() const;

  // Puts the scale s of the `scaled` edges into the state, with the prior log s ~ N(0, sigma_log²)
  // (sigma_log > 0; e.g. 0.05 for an odometry stated to read within 5 %). Call once, before solving.
  void estimate_scale(double sigma_log);
  bool estimates_scale() const;
  double scale() const;            // the current estimate of s (1 without estimate_scale)
  double scale_sigma_log() const;  // its σ on log s from the prior and the forgotten edges alone

  // Minimises the sum of squared, information-weighted edge errors (Levenberg–Marquardt, sparse Cholesky
  // or dense QR for small graphs), single-threaded unless told otherwise.
  PoseGraphSolve solve(int64_t max_iterations = 50, int threads = 1);

 private:
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace trig::geometry
