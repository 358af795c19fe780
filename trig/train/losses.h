#pragma once
// The training objective (paper, appendix "Training Objective"; DESIGN §7):
//   L = L_depth + L_pmap + L_pose,   L_pose = L_traj + L_rig (+ the FoV term, as VGGT).
//
// Depth and point maps use VGGT's regression loss (training/loss.py): err = ‖pred − gt‖ at valid
// pixels, conf term γ·err·c − α·log c (γ 1, α 0.2), plus the plain err, both filtered at the 0.98
// quantile, plus the multi-scale (4 scales) gradient term.
//
// Pose: relative poses rel(i,j) = E_i·E_j⁻¹ of cam_from_ref E (the paper's T_{w→c}·(T_{w→c})⁻¹) on
//  - trajectory pairs: same camera, different times (L_traj);
//  - rig pairs: same time, different cameras (L_rig);
// each with π³'s relative pose loss: 10·Huber_δ=0.1(translation) + 0.1·geodesic angle (radians)
// (reference/related_work.md §2.5–2.6). Every camera-head iteration k of K is supervised with weight
// 0.6^(K−1−k) and the weighted sum is divided by K, as VGGT's compute_camera_loss does.
// The "vggt" pose loss (ablation) is VGGT's L1 on the pose encoding (T 1, R 1, FoV 0.5, overall 5).
//
// Units: targets are divided by the clip scale s (DESIGN §4.3) — the model's normalised units.

#include <ATen/ATen.h>

#include <map>
#include <string>
#include <vector>

#include "trig/data/scene.h"
#include "trig/model/trig_model.h"

namespace trig::train {

// The `loss:` section of a training config.
struct LossOptions {
  std::string pose = "decoupled";  // decoupled | vggt (the ablation "VGGT pose loss")
  double pose_weight = 1.0;        // decoupled: the 10/0.1 factors are inside L_traj / L_rig
  double translation_weight = 10.0;  // π³: 100·Huber ×0.1
  double rotation_weight = 0.1;      // π³: 1·angle ×0.1
  double huber_delta = 0.1;
  double fov_weight = 0.5;           // VGGT's weight_focal
  double iteration_gamma = 0.6;      // 0.6^(K−1−k)
  // Which pairs: the method section supervises every camera stream and every timestamp; the appendix
  // describes the front camera (trajectory) and t = 0 (rig) only. Both are available.
  std::string traj_pairs = "all_cameras";  // all_cameras | front_camera
  std::string rig_pairs = "all_frames";    // all_frames | first_frame
  double vggt_pose_weight = 5.0;           // VGGT: camera loss weight 5, T 1, R 1, FoV 0.5

  double depth_weight = 1.0;
  double point_weight = 1.0;
  double conf_gamma = 1.0;     // VGGT gamma
  double conf_alpha = 0.2;     // VGGT alpha
  double valid_quantile = 0.98;  // VGGT valid_range (≤ 0: no filtering)
  int64_t gradient_scales = 4;   // VGGT gradient_loss_multi_scale_wrapper, "grad"
  int64_t min_valid_pixels = 100;  // VGGT: a batch with fewer valid pixels gets a zero loss
  double max_depth = 0.0;          // metres; 0 = no upper bound on GT depth

  template <class V>
  void visit(V&& v) {
    v("pose", pose);
    v("pose_weight", pose_weight);
    v("translation_weight", translation_weight);
    v("rotation_weight", rotation_weight);
    v("huber_delta", huber_delta);
    v("fov_weight", fov_weight);
    v("iteration_gamma", iteration_gamma);
    v("traj_pairs", traj_pairs);
    v("rig_pairs", rig_pairs);
    v("vggt_pose_weight", vggt_pose_weight);
    v("depth_weight", depth_weight);
    v("point_weight", point_weight);
    v("conf_gamma", conf_gamma);
    v("conf_alpha", conf_alpha);
    v("valid_quantile", valid_quantile);
    v("gradient_scales", gradient_scales);
    v("min_valid_pixels", min_valid_pixels);
    v("max_depth", max_depth);
  }
  void check() const;
};

// Ground truth of a batch in the model's layout (S = T·C views, time-major) and normalised units.
struct Targets {
  int64_t frames = 0, cameras = 0, height = 0, width = 0;
  at::Tensor images;        // [B,S,3,H,W] float32
  at::Tensor cam_from_ref;  // [B,S,4,4] float32, translations / s
  at::Tensor intrinsics;    // [B,S,3,3] float32
  at::Tensor depth;         // [B,S,H,W] float32, / s (0 where invalid)
  at::Tensor points;        // [B,S,H,W,3] float32 in the reference camera frame, / s
  at::Tensor mask;          // [B,S,H,W] bool: finite depth > 0 (and < max_depth)
  at::Tensor view_valid;    // [B,S] bool: finite ground-truth pose
  at::Tensor scale;         // [B] float64 clip scale s (metres)
  model::PriorInputs prior;  // metric cam_from_ref / intrinsics for the pose prior
};

// Builds the targets from a collated batch (on `device`).
// `scale_reference`: the model's prior.scale ("clip" | "rig"), so that targets and predictions share s.
Targets make_targets(const data::Batch& batch, const LossOptions& options, c10::Device device,
                     const std::string& scale_reference = "clip");

// Every loss term (0-d tensors) and the total under "loss".
using LossTerms = std::map<std::string, at::Tensor>;
LossTerms compute_losses(const model::ModelOutputs& outputs, const Targets& targets, const LossOptions& options);

// ---- the pieces, exposed for tests ----

// F.huber_loss(…, reduction="mean") with quadratic zone |e| < delta.
at::Tensor huber_loss(const at::Tensor& error, double delta);
// Geodesic angle between rotations [...,3,3] in radians, atan2(‖sin‖, cos) form: exactly 0 for equal
// rotations, finite gradients everywhere except at π.
at::Tensor geodesic_angle(const at::Tensor& rotation_a, const at::Tensor& rotation_b);

// View-index pairs (i, j), i ≠ j, ordered, for S = T·C time-major views.
struct PosePairs {
  at::Tensor first, second;  // [N] int64
};
PosePairs trajectory_pairs(int64_t frames, int64_t cameras, bool front_camera_only);
PosePairs rig_pairs(int64_t frames, int64_t cameras, bool first_frame_only);

struct RelativePoseLoss {
  at::Tensor translation, rotation, total;  // Huber mean, angle mean, weighted sum
};
// π³'s relative pose loss on the given pairs of cam_from_ref [B,S,4,4] (or [B,S,3,4]); pairs whose
// views are not both valid (view_valid [B,S]) are left out. Zero (with gradient) when none is left.
RelativePoseLoss relative_pose_loss(const at::Tensor& pred_cam_from_ref, const at::Tensor& gt_cam_from_ref,
                                    const at::Tensor& view_valid, const PosePairs& pairs, const LossOptions& options);

struct RegressionLoss {
  at::Tensor conf, reg, grad;
};
// VGGT's regression_loss: pred/gt [B,S,H,W,C], mask [B,S,H,W] bool, conf [B,S,H,W].
RegressionLoss regression_loss(const at::Tensor& pred, const at::Tensor& gt, const at::Tensor& mask, const at::Tensor& conf,
                               const LossOptions& options);
// VGGT's gradient_loss at one scale: pred/gt [N,H,W,C], mask [N,H,W].
at::Tensor gradient_loss(const at::Tensor& pred, const at::Tensor& gt, const at::Tensor& mask);
// VGGT's filter_by_quantile (min 1000 elements, hard max 100, nearest-rank quantile).
at::Tensor filter_by_quantile(const at::Tensor& values, double quantile);

}  // namespace trig::train
