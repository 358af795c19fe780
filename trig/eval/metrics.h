#pragma once
// Evaluation metrics as pure functions (DESIGN §7; paper appendix "Evaluation Metrics";
// reference/related_work.md §3.6, DVGT's `dvgt/evaluation/metrics/`).
//
//  - Accuracy / Completeness (paper eqs. acc/comp): Acc = (1/|P|) Σ_p min_g ‖p − g‖₂ over predicted
//    points, Comp = (1/|G|) Σ_g min_p ‖g − p‖₂ over ground-truth points — exact nearest neighbours
//    (DVGT: kaolin sided_distance then sqrt; here nanoflann KD-trees), no subsampling, metres.
//  - Abs Rel = mean |p − g| / g and δ<1.25 = fraction with max(p/g, g/p) < 1.25, both with values
//    clamped at >= 1e-6 (DVGT depth_metrics.py), pooled over the given pixels.
//  - Pose: RRA = geodesic angle of R_pred·R_gtᵀ of the relative poses, RTA = angle between their
//    translation directions folded for sign ambiguity, min(e, 180° − e) (VGGT's translation_angle);
//    AUC@τ = VGGT's calculate_auc_np: np.histogram of max(RRA, RTA) with 1° bins over [0, τ] (the last
//    bin closed), cumsum / number of pairs, mean over the τ bins, × 100.
//  - Umeyama Sim(3): trig/geometry/umeyama.h (not duplicated here).
//
// Every function is deterministic: the nearest-neighbour queries run on several threads over query
// chunks, but each query's distance is stored in its own slot and the sum is taken sequentially, so
// the result does not depend on the thread count.

#include <ATen/ATen.h>

#include <cstdint>
#include <vector>

namespace trig::eval {

// Distance from each query point [N,3] to its nearest neighbour in `reference` [M,3] (exact, L2,
// metres, float64 [N]). M = 0 gives +inf everywhere. threads <= 0 = hardware threads.
at::Tensor nearest_distances(const at::Tensor& queries, const at::Tensor& reference, int threads = 0);

struct AccComp {
  double accuracy = 0;      // mean over predicted points of the distance to the nearest GT point
  double completeness = 0;  // mean over GT points of the distance to the nearest predicted point
};
// predicted [N,3], ground_truth [M,3] (any float dtype). NaN for both when either set is empty.
AccComp accuracy_completeness(const at::Tensor& predicted, const at::Tensor& ground_truth, int threads = 0);

struct DepthMetrics {
  double abs_rel = 0;   // mean |p − g| / g
  double delta = 0;     // fraction with max(p/g, g/p) < threshold (1.25)
  int64_t count = 0;    // pixels pooled
};
// predicted, ground_truth: same shape (any); mask: bool of that shape, or undefined = all.
// NaN metrics when no pixel is selected.
DepthMetrics depth_metrics(const at::Tensor& predicted, const at::Tensor& ground_truth, const at::Tensor& mask = {},
                           double delta_threshold = 1.25);

struct PairErrors {
  std::vector<double> rotation_deg;     // RRA per pair
  std::vector<double> translation_deg;  // RTA per pair
  // In the poses' units, per pair: ‖t_pred − t_gt‖, ‖t_pred‖ and ‖t_gt‖ of the relative translations
  // (the AUC sees directions only; these see the ego motion's length).
  std::vector<double> translation_error, pred_translation, gt_translation;
  std::vector<double> max_deg() const;  // max(RRA, RTA) per pair
  size_t size() const { return rotation_deg.size(); }
};

// Relative-pose errors over all pairs i < j of `frames` (indices into the poses; empty = all).
// Poses are a_from_world [N,4,4] (any rigid world→body form; the relative pose is P_i·P_j⁻¹ as in
// DVGT/VGGT). Translation direction of zero-length translations: when both the predicted and the GT
// relative translation are shorter than `zero_translation` metres the error is 0; when only one is,
// it is 90° (VGGT's value for a zero vector).
PairErrors relative_pose_errors(const at::Tensor& pred_from_world, const at::Tensor& gt_from_world,
                                const std::vector<int64_t>& frames = {}, double zero_translation = 1e-6);

// Geodesic angle between two rotations [3,3] in degrees, and the sign-folded angle between two
// translation directions in degrees (see relative_pose_errors for zero lengths).
double rotation_error_deg(const at::Tensor& r_pred, const at::Tensor& r_gt);
double translation_direction_error_deg(const at::Tensor& t_pred, const at::Tensor& t_gt, double zero_translation = 1e-6);

// AUC@τ (× 100) of the pair errors (VGGT's binning; see the header comment). NaN for no pairs.
// NaN errors count as pairs that never pass.
double pose_auc(const std::vector<double>& errors_deg, int64_t max_threshold_deg);
// Percentage of errors < threshold (RRA@τ / RTA@τ). NaN for no pairs.
double accuracy_below(const std::vector<double>& errors_deg, double threshold_deg);
// The cumulative accuracy curve: out[k] = % of errors < k for k = 0..max_threshold (for plots).
std::vector<double> accuracy_curve(const std::vector<double>& errors_deg, int64_t max_threshold_deg);

}  // namespace trig::eval
