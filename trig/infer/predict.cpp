#include "trig/infer/predict.h"

#include <optional>

#include "trig/core/error.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/pose_encoding.h"
#include "trig/geometry/transform.h"

namespace trig::infer {

PriorMode parse_prior_mode(const std::string& name, const std::string& option) {
  if (name == "full") return PriorMode::kFull;
  if (name == "rig") return PriorMode::kRig;
  if (name == "none") return PriorMode::kNone;
  throw Error("", option, "must be full, rig or none, got '" + name + "'");
}

const char* prior_mode_name(PriorMode mode) {
  switch (mode) {
    case PriorMode::kFull: return "full";
    case PriorMode::kRig: return "rig";
    default: return "none";
  }
}

bool model_takes_prior(const model::TrigModel& net) { return net->options().prior.type != "none"; }

std::optional<model::PriorInputs> prior_inputs(const model::TrigModel& net, const data::Clip& clip, PriorMode mode,
                                               c10::Device device) {
  if (mode == PriorMode::kNone || !model_takes_prior(net)) return std::nullopt;
  const int64_t T = clip.frames(), C = clip.cameras();
  at::Tensor cam_from_ref;
  if (mode == PriorMode::kFull) {
    cam_from_ref = data::cam_from_ref(clip);
  } else {
    // cam_c_from_cam_0 of the rig, the same at every timestamp: nothing of the ego motion.
    const auto rig = at::matmul(geometry::invert_rigid(clip.ego_from_cam), clip.ego_from_cam[0]);  // [C,4,4]
    cam_from_ref = rig.unsqueeze(0).expand({T, C, 4, 4});
  }
  return model::PriorInputs{cam_from_ref.reshape({1, T * C, 4, 4}).to(device, at::kFloat),
                            clip.intrinsics.reshape({1, T * C, 3, 3}).to(device, at::kFloat), mode == PriorMode::kFull};
}

at::Tensor cam_from_view0(const at::Tensor& cam_from_x) {
  TRIG_CHECK(cam_from_x.dim() >= 3 && cam_from_x.size(-1) == 4 && cam_from_x.size(-2) == 4, "", "cam_from_x",
             "expected [...,S,4,4], got ", cam_from_x.sizes());
  const auto view0 = cam_from_x.select(-3, 0).unsqueeze(-3);  // [...,1,4,4]
  return geometry::relative_transform(cam_from_x, view0.expand_as(cam_from_x));
}

std::string resolve_points(const model::TrigModel& net, const std::string& points, const std::string& option) {
  TRIG_CHECK(points == "head" || points == "depth" || points == "auto", "", option, "must be auto, head or depth, got '",
             points, "'");
  if (points != "auto") return points;
  return net->options().dpt.points ? "head" : "depth";
}

ClipPrediction prediction_from_outputs(const model::ModelOutputs& out, int64_t frames, int64_t height, int64_t width,
                                       const at::Tensor& frame_index, const std::string& points, at::Tensor* gauge) {
  TRIG_CHECK(points == "head" || points == "depth", "", "eval.points", "must be head or depth, got '", points, "'");
  const auto depth = out.metric ? out.metric_depth() : out.depth;
  const auto pose = out.metric ? out.metric_pose_enc() : out.pose_enc;
  TRIG_CHECK(pose.defined(), "", "model.camera_head.enabled",
             "the model has no camera head; predictions, evaluation and streams need it");
  TRIG_CHECK(depth.defined(), "", "model.dpt.depth",
             "the model has no depth head; predictions, evaluation and streams need it (a pose-only model is "
             "trained and validated, not run by trig_infer or trig_eval)");
  TRIG_CHECK(points == "depth" || out.world_points.defined(), "", "model",
             "eval.points: head needs the point head enabled (or set eval.points: depth)");
  TRIG_CHECK(frames >= 1 && depth.dim() >= 2, "", "frames", "expected >= 1 frames and outputs [1,S,...], got ", frames,
             " and ", depth.sizes());
  const int64_t T = frames, S = depth.size(1), C = S / T, H = height, W = width;
  TRIG_CHECK(out.depth.size(0) == 1 && S == T * C, "", "model", "expected one clip of ", T, " frames, got outputs ",
             out.depth.sizes());
  ClipPrediction p;
  p.frame_index = frame_index;
  p.depth = depth.to(at::kCPU, at::kFloat).reshape({T, C, H, W});
  const auto decoded = geometry::extrinsics_from_pose_encoding(pose.to(at::kCPU, at::kDouble)[0], H, W);
  at::Tensor cam_from_ref;  // [S,4,4]
  if (gauge && gauge->defined()) {
    cam_from_ref = geometry::relative_transform(decoded.cam_from_ref, gauge->unsqueeze(0).expand_as(decoded.cam_from_ref));
  } else {
    if (gauge) *gauge = decoded.cam_from_ref[0].clone();
    cam_from_ref = cam_from_view0(decoded.cam_from_ref);
  }
  p.cam_from_ref = cam_from_ref.to(at::kFloat).reshape({T, C, 4, 4});
  p.depth_conf = out.depth_conf.to(at::kCPU, at::kFloat).reshape({T, C, H, W});
  if (points == "head") {
    const auto world = out.metric ? out.metric_world_points() : out.world_points;
    p.points = world.to(at::kCPU, at::kFloat).reshape({T, C, H, W, 3});
    p.points_conf = out.world_points_conf.to(at::kCPU, at::kFloat).reshape({T, C, H, W});
  } else {
    p.points = geometry::points_in_ref_from_depth(p.depth.reshape({S, H, W}).to(at::kDouble), decoded.intrinsics,
                                                  geometry::invert_rigid(cam_from_ref))
                   .to(at::kFloat)
                   .reshape({T, C, H, W, 3});
    p.points_conf = p.depth_conf;
  }
  return p;
}

ClipPrediction predict_clip(model::TrigModel& net, const data::Clip& clip, PriorMode prior, const std::string& points,
                            c10::Device device) {
  const int64_t T = clip.frames(), C = clip.cameras(), H = clip.images.size(3), W = clip.images.size(4);
  const auto images = clip.images.reshape({1, T * C, 3, H, W}).to(device);
  at::NoGradGuard no_grad;
  // Eval mode for this call (no prior dropout), and the caller's mode back afterwards (the trainer's
  // validation calls it between training steps).
  const bool was_training = net->is_training();
  net->eval();
  model::ModelOutputs out;
  try {
    out = net->forward(images, T, prior_inputs(net, clip, prior, device));
  } catch (...) {
    net->train(was_training);
    throw;
  }
  net->train(was_training);
  return prediction_from_outputs(out, T, H, W, at::tensor(clip.frame_indices, at::kLong), points);
}

}  // namespace trig::infer
