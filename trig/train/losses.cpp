#include "trig/train/losses.h"

#include <cmath>

#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/pose_encoding.h"
#include "trig/geometry/transform.h"

namespace trig::train {
namespace {

// VGGT's check_and_fix_inf_nan: non-finite -> 0, then clamp to ±100.
at::Tensor fix_non_finite(const at::Tensor& t, double hard_max = 100.0) {
  return at::where(at::isfinite(t), t, at::zeros_like(t)).clamp(-hard_max, hard_max);
}

// A zero that keeps the graph (VGGT's `(0.0 * pred).mean()`), so every term is always a tensor with grad.
at::Tensor zero_like_graph(const at::Tensor& t) { return (t * 0).mean(); }

at::Tensor cam_from_ref_4x4(const at::Tensor& t) { return t.size(-2) == 4 ? t : geometry::to_homogeneous(t); }

}  // namespace

void LossOptions::check() const {
  check_choice(pose, {"decoupled", "vggt"}, "pose");
  check_choice(traj_pairs, {"all_cameras", "front_camera"}, "traj_pairs");
  check_choice(rig_pairs, {"all_frames", "first_frame"}, "rig_pairs");
  TRIG_CHECK(huber_delta > 0, "", "huber_delta", "must be > 0");
  TRIG_CHECK(iteration_gamma > 0, "", "iteration_gamma", "must be > 0");
  TRIG_CHECK(conf_alpha >= 0 && conf_gamma >= 0, "", "conf_alpha", "conf_alpha and conf_gamma must be >= 0");
  TRIG_CHECK(valid_quantile <= 1, "", "valid_quantile", "must be <= 1 (<= 0 disables the filter)");
  TRIG_CHECK(gradient_scales >= 0, "", "gradient_scales", "must be >= 0");
  TRIG_CHECK(max_depth >= 0, "", "max_depth", "must be >= 0 (0 = no bound)");
  for (double w : {pose_weight, translation_weight, rotation_weight, fov_weight, vggt_pose_weight, depth_weight, point_weight})
    TRIG_CHECK(w >= 0 && std::isfinite(w), "", "pose_weight", "loss weights must be finite and >= 0");
}

Targets make_targets(const data::Batch& batch, const LossOptions& options, c10::Device device,
                     const std::string& scale_reference) {
  TRIG_CHECK(batch.images.defined() && batch.images.dim() == 6, "", "batch", "expected images [B,T,C,3,H,W]");
  Targets t;
  const int64_t b = batch.images.size(0);
  t.frames = batch.images.size(1);
  t.cameras = batch.images.size(2);
  t.height = batch.images.size(4);
  t.width = batch.images.size(5);
  const int64_t s = t.frames * t.cameras;
  const auto dev64 = at::TensorOptions().device(device).dtype(at::kDouble);

  t.images = batch.images.reshape({b, s, 3, t.height, t.width}).to(device, at::kFloat);
  auto cfr = batch.cam_from_ref.reshape({b, s, 4, 4}).to(dev64);
  auto intr = batch.intrinsics.reshape({b, s, 3, 3}).to(dev64);
  t.view_valid = at::isfinite(cfr).flatten(-2).all(-1) & at::isfinite(intr).flatten(-2).all(-1);
  // Invalid views become identity so that nothing downstream sees a NaN; they are masked out anyway.
  const auto vv4 = t.view_valid.unsqueeze(-1).unsqueeze(-1);
  cfr = at::where(vv4, cfr, at::eye(4, dev64).expand_as(cfr));
  intr = at::where(vv4, intr, at::eye(3, dev64).expand_as(intr));
  t.scale = geometry::scale_of(cfr, t.cameras, scale_reference);  // [B], DESIGN §4.3 / docs/learning.md

  auto depth = batch.depth.reshape({b, s, t.height, t.width}).to(dev64);
  auto mask = at::isfinite(depth) & (depth > 0) & t.view_valid.unsqueeze(-1).unsqueeze(-1);
  if (options.max_depth > 0) mask = mask & (depth < options.max_depth);
  depth = at::where(mask, depth, at::zeros_like(depth));
  auto points = geometry::points_in_ref_from_depth(depth, intr, geometry::invert_rigid(cfr));
  points = at::where(mask.unsqueeze(-1), points, at::zeros_like(points));

  const auto inv_s = (1.0 / t.scale).view({b, 1, 1, 1});
  t.mask = mask;
  // VGGT's check_and_fix_inf_nan on the ground truth (clamp ±100 in normalised units).
  t.depth = fix_non_finite(depth * inv_s).to(at::kFloat);
  t.points = fix_non_finite(points * inv_s.unsqueeze(-1)).to(at::kFloat);
  auto normalised = cfr.clone();
  normalised.narrow(-2, 0, 3).narrow(-1, 3, 1).mul_(inv_s);
  t.cam_from_ref = normalised.to(at::kFloat);
  t.intrinsics = intr.to(at::kFloat);
  t.prior = model::PriorInputs{cfr.to(at::kFloat), intr.to(at::kFloat)};
  return t;
}

at::Tensor huber_loss(const at::Tensor& error, double delta) {
  const auto a = error.abs();
  return at::where(a < delta, 0.5 * a * a, delta * (a - 0.5 * delta)).mean();
}

at::Tensor geodesic_angle(const at::Tensor& rotation_a, const at::Tensor& rotation_b) {
  const auto r = at::matmul(rotation_a, rotation_b.transpose(-1, -2));
  const auto cos2 = r.diagonal(0, -2, -1).sum(-1) - 1;  // 2·cos θ
  const auto vx = r.select(-2, 2).select(-1, 1) - r.select(-2, 1).select(-1, 2);
  const auto vy = r.select(-2, 0).select(-1, 2) - r.select(-2, 2).select(-1, 0);
  const auto vz = r.select(-2, 1).select(-1, 0) - r.select(-2, 0).select(-1, 1);
  const auto n2 = vx * vx + vy * vy + vz * vz;  // (2·sin θ)²
  // Double `where` so that the sqrt's gradient at 0 is 0, not NaN.
  const auto positive = n2 > 0;
  const auto sin2 = at::where(positive, at::where(positive, n2, at::ones_like(n2)).sqrt(), at::zeros_like(n2));
  return at::atan2(sin2, cos2);
}

namespace {

// Ordered pairs (i, j), i ≠ j, of time-major views s = t·C + c that `keep(ti, ci, tj, cj)` accepts.
template <class Keep>
PosePairs view_pairs(int64_t frames, int64_t cameras, Keep keep) {
  std::vector<int64_t> first, second;
  for (int64_t i = 0; i < frames * cameras; ++i)
    for (int64_t j = 0; j < frames * cameras; ++j)
      if (i != j && keep(i / cameras, i % cameras, j / cameras, j % cameras)) {
        first.push_back(i);
        second.push_back(j);
      }
  return {at::tensor(first, at::kLong), at::tensor(second, at::kLong)};
}

}  // namespace

PosePairs trajectory_pairs(int64_t frames, int64_t cameras, bool front_camera_only) {
  return view_pairs(frames, cameras, [&](int64_t, int64_t ci, int64_t, int64_t cj) { return ci == cj && (!front_camera_only || ci == 0); });
}

PosePairs rig_pairs(int64_t frames, int64_t cameras, bool first_frame_only) {
  return view_pairs(frames, cameras, [&](int64_t ti, int64_t, int64_t tj, int64_t) { return ti == tj && (!first_frame_only || ti == 0); });
}

RelativePoseLoss relative_pose_loss(const at::Tensor& pred_cam_from_ref, const at::Tensor& gt_cam_from_ref,
                                    const at::Tensor& view_valid, const PosePairs& pairs, const LossOptions& options) {
  RelativePoseLoss out;
  const auto pred = cam_from_ref_4x4(pred_cam_from_ref);
  const auto gt = cam_from_ref_4x4(gt_cam_from_ref).to(pred.scalar_type());
  if (pairs.first.numel() == 0) {
    out.translation = out.rotation = out.total = zero_like_graph(pred);
    return out;
  }
  const auto i = pairs.first.to(pred.device()), j = pairs.second.to(pred.device());
  const auto valid = view_valid.index_select(1, i) & view_valid.index_select(1, j);  // [B,N]
  if (!valid.any().item<bool>()) {
    out.translation = out.rotation = out.total = zero_like_graph(pred);
    return out;
  }
  // rel(i,j) = E_i·E_j⁻¹: view j in view i's camera frame (π³'s inv(P_i)·P_j for cam→world P).
  const auto rel_pred = geometry::relative_transform(pred.index_select(1, i), pred.index_select(1, j)).index({valid});
  const auto rel_gt = geometry::relative_transform(gt.index_select(1, i), gt.index_select(1, j)).index({valid});
  out.translation = huber_loss(geometry::translation_of(rel_pred) - geometry::translation_of(rel_gt), options.huber_delta);
  out.rotation = geodesic_angle(geometry::rotation_of(rel_pred), geometry::rotation_of(rel_gt)).mean();
  out.total = options.translation_weight * out.translation + options.rotation_weight * out.rotation;
  return out;
}

at::Tensor filter_by_quantile(const at::Tensor& values_in, double quantile) {
  constexpr int64_t kMinElements = 1000;
  constexpr double kHardMax = 100.0;
  if (values_in.numel() <= kMinElements) return values_in;
  const auto values = values_in.flatten().clamp_max(kHardMax);
  // torch_quantile(…, "nearest"): k = round(q·(n−1)) + 1 with Python's round-half-to-even.
  const int64_t k = static_cast<int64_t>(std::nearbyint(quantile * static_cast<double>(values.numel() - 1))) + 1;
  const double threshold = std::min(std::get<0>(at::kthvalue(values.detach(), k)).item<double>(), kHardMax);
  const auto keep = values < threshold;
  if (keep.sum().item<int64_t>() > kMinElements) return values.index({keep});
  return values;
}

at::Tensor gradient_loss(const at::Tensor& pred, const at::Tensor& gt, const at::Tensor& mask_in) {
  const auto mask = mask_in.unsqueeze(-1).expand_as(pred).to(pred.scalar_type());
  const auto diff = mask * (pred - gt);
  const auto w = pred.size(2), h = pred.size(1);
  auto grad_x = (diff.narrow(2, 1, w - 1) - diff.narrow(2, 0, w - 1)).abs() * (mask.narrow(2, 1, w - 1) * mask.narrow(2, 0, w - 1));
  auto grad_y = (diff.narrow(1, 1, h - 1) - diff.narrow(1, 0, h - 1)).abs() * (mask.narrow(1, 1, h - 1) * mask.narrow(1, 0, h - 1));
  const auto divisor = mask.sum();
  if (divisor.item<double>() == 0) return zero_like_graph(pred);
  return (grad_x.clamp_max(100).sum() + grad_y.clamp_max(100).sum()) / divisor;
}

RegressionLoss regression_loss(const at::Tensor& pred, const at::Tensor& gt, const at::Tensor& mask, const at::Tensor& conf,
                               const LossOptions& options) {
  TORCH_CHECK(pred.dim() == 5 && pred.sizes() == gt.sizes(), "regression_loss: pred and gt must be [B,S,H,W,C], got ",
              pred.sizes(), " and ", gt.sizes());
  RegressionLoss out;
  const auto reg = fix_non_finite((gt.index({mask}) - pred.index({mask})).norm(2, {-1}));
  const auto c = conf.index({mask});
  auto conf_term = fix_non_finite(options.conf_gamma * reg * c - options.conf_alpha * c.log());

  const int64_t b = pred.size(0), s = pred.size(1), h = pred.size(2), w = pred.size(3), ch = pred.size(4);
  out.grad = zero_like_graph(pred);
  if (options.gradient_scales > 0) {
    const auto p = pred.reshape({b * s, h, w, ch}), g = gt.reshape({b * s, h, w, ch});
    const auto m = mask.reshape({b * s, h, w});
    at::Tensor total;
    for (int64_t k = 0; k < options.gradient_scales; ++k) {
      const int64_t step = int64_t{1} << k;
      auto sub = [&](const at::Tensor& t) { return t.slice(1, 0, h, step).slice(2, 0, w, step); };
      const auto term = gradient_loss(sub(p), sub(g), sub(m));
      total = total.defined() ? total + term : term;
    }
    out.grad = total / static_cast<double>(options.gradient_scales);
  }
  if (reg.numel() == 0) {
    out.conf = out.reg = zero_like_graph(pred);
    return out;
  }
  auto r = reg;
  if (options.valid_quantile > 0) {
    conf_term = filter_by_quantile(conf_term, options.valid_quantile);
    r = filter_by_quantile(r, options.valid_quantile);
  }
  out.conf = fix_non_finite(conf_term).mean();
  out.reg = fix_non_finite(r).mean();
  return out;
}

LossTerms compute_losses(const model::ModelOutputs& outputs, const Targets& targets, const LossOptions& options) {
  LossTerms terms;
  at::Tensor total;
  auto add = [&](const at::Tensor& t, double weight) {
    if (weight == 0) return;
    total = total.defined() ? total + weight * t : weight * t;
  };
  const bool enough_pixels = targets.mask.sum().item<int64_t>() >= options.min_valid_pixels;

  if (outputs.depth.defined()) {
    RegressionLoss d;
    if (enough_pixels) {
      d = regression_loss(outputs.depth, targets.depth.unsqueeze(-1), targets.mask, outputs.depth_conf, options);
    } else {
      d.conf = d.reg = d.grad = zero_like_graph(outputs.depth);
    }
    terms["depth_conf"] = d.conf;
    terms["depth_reg"] = d.reg;
    terms["depth_grad"] = d.grad;
    add(d.conf + d.reg + d.grad, options.depth_weight);  // VGGT adds all three
  }
  if (outputs.world_points.defined()) {
    RegressionLoss p;
    if (enough_pixels) {
      p = regression_loss(outputs.world_points, targets.points, targets.mask, outputs.world_points_conf, options);
    } else {
      p.conf = p.reg = p.grad = zero_like_graph(outputs.world_points);
    }
    terms["point_conf"] = p.conf;
    terms["point_reg"] = p.reg;
    terms["point_grad"] = p.grad;
    add(p.conf + p.reg + p.grad, options.point_weight);
  }

  if (!outputs.pose_enc_list.empty()) {
    const int64_t k_total = static_cast<int64_t>(outputs.pose_enc_list.size());
    const auto gt_enc = geometry::pose_encoding_from_extrinsics(targets.cam_from_ref, targets.intrinsics, targets.height, targets.width);
    const auto vv = targets.view_valid;
    const auto any_view = vv.any().item<bool>();
    auto masked_mean_abs = [&](const at::Tensor& d, double clamp_max) {
      if (!any_view) return zero_like_graph(d);
      return fix_non_finite(d.index({vv}).abs()).clamp_max(clamp_max).mean();
    };
    if (options.pose == "decoupled") {
      const auto traj = trajectory_pairs(targets.frames, targets.cameras, options.traj_pairs == "front_camera");
      const auto rig = rig_pairs(targets.frames, targets.cameras, options.rig_pairs == "first_frame");
      at::Tensor l_traj, l_rig, l_fov, traj_t, traj_r, rig_t, rig_r;
      for (int64_t k = 0; k < k_total; ++k) {
        const double w = std::pow(options.iteration_gamma, static_cast<double>(k_total - 1 - k)) / static_cast<double>(k_total);
        const auto& enc = outputs.pose_enc_list[static_cast<size_t>(k)];
        const auto pred = geometry::extrinsics_from_pose_encoding(enc, targets.height, targets.width).cam_from_ref;
        const auto lt = relative_pose_loss(pred, targets.cam_from_ref, vv, traj, options);
        const auto lr = relative_pose_loss(pred, targets.cam_from_ref, vv, rig, options);
        const auto lf = masked_mean_abs(enc.narrow(-1, 7, 2) - gt_enc.narrow(-1, 7, 2), 100.0);
        l_traj = l_traj.defined() ? l_traj + w * lt.total : w * lt.total;
        l_rig = l_rig.defined() ? l_rig + w * lr.total : w * lr.total;
        l_fov = l_fov.defined() ? l_fov + w * lf : w * lf;
        if (k == k_total - 1) {
          traj_t = lt.translation, traj_r = lt.rotation, rig_t = lr.translation, rig_r = lr.rotation;
        }
      }
      terms["pose_traj"] = l_traj;
      terms["pose_rig"] = l_rig;
      terms["pose_fov"] = l_fov;
      // The last iteration's raw components, for the logs (Huber in normalised units, angle in degrees).
      terms["traj_translation"] = traj_t.detach();
      terms["traj_rotation_deg"] = traj_r.detach() * (180.0 / M_PI);
      terms["rig_translation"] = rig_t.detach();
      terms["rig_rotation_deg"] = rig_r.detach() * (180.0 / M_PI);
      add(l_traj + l_rig + options.fov_weight * l_fov, options.pose_weight);
    } else {
      // VGGT's compute_camera_loss (l1): T clamped at 100, raw quaternion difference, FoV.
      at::Tensor lt, lr, lf;
      for (int64_t k = 0; k < k_total; ++k) {
        const double w = std::pow(options.iteration_gamma, static_cast<double>(k_total - 1 - k)) / static_cast<double>(k_total);
        const auto d = outputs.pose_enc_list[static_cast<size_t>(k)] - gt_enc;
        const auto t = w * masked_mean_abs(d.narrow(-1, 0, 3), 100.0);
        const auto r = w * masked_mean_abs(d.narrow(-1, 3, 4), 100.0);
        const auto f = w * masked_mean_abs(d.narrow(-1, 7, 2), 100.0);
        lt = lt.defined() ? lt + t : t;
        lr = lr.defined() ? lr + r : r;
        lf = lf.defined() ? lf + f : f;
      }
      terms["pose_T"] = lt;
      terms["pose_R"] = lr;
      terms["pose_FL"] = lf;
      add(lt + lr + options.fov_weight * lf, options.vggt_pose_weight);
    }
  }
  TRIG_CHECK(total.defined(), "", "loss", "the model has no head that a loss applies to");
  terms["loss"] = total;
  return terms;
}

}  // namespace trig::train
