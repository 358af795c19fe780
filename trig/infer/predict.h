#pragma once
// One clip through the model -> the predictions of DESIGN §7 (what trig_eval scores and trig_infer
// writes), metric when a prior fixed the scale.
//
// The gauge. TRIG is trained with relative pose losses (L_traj + L_rig, after π³), which leave free the
// frame the camera head predicts in: its view 0 need not be the identity (a 250-step `tiny` model put
// it ~100° away). The format has view 0 = identity, so the predicted cameras are re-expressed in the
// predicted view 0's frame: cam_from_ref[s] = cam_from_x[s] · (cam_from_x[0])⁻¹. Relative poses, and so
// the pose AUC, do not change; for a VGGT-trained model (view 0 supervised at the identity) it removes
// only its residual error at view 0.
//
// Points ("eval.points"): "head" = the point head's map (in the reference frame the point loss fixes);
// "depth" = the depth head's map back-projected with the predicted intrinsics (from the FoV) and the
// gauge-fixed cameras, which VGGT's README reports as usually more accurate than its point head.

#include <ATen/ATen.h>
#include <c10/core/Device.h>

#include <optional>
#include <string>

#include "trig/data/scene.h"
#include "trig/infer/prediction.h"
#include "trig/model/trig_model.h"

namespace trig::infer {

// Which prior a run feeds the model: the rig and the ego trajectory ("full"), the rig calibration only
// ("rig": the model estimates the ego motion; decoupled prior with the rig scale), or none.
enum class PriorMode { kFull, kRig, kNone };
PriorMode parse_prior_mode(const std::string& name, const std::string& option = "--prior");  // full | rig | none
const char* prior_mode_name(PriorMode mode);

// Whether the model has a prior encoder at all (model.prior.type other than none).
bool model_takes_prior(const model::TrigModel& net);

// The model's prior inputs for a clip (views time-major, batch 1) in the given mode, or none when the
// mode is kNone or the model has no prior encoder. kRig gives every timestamp the rig's own relative
// poses (the ego trajectory is never read); the model ignores all but timestamp 0's.
std::optional<model::PriorInputs> prior_inputs(const model::TrigModel& net, const data::Clip& clip, PriorMode mode,
                                               c10::Device device);

// cam_from_x [...,S,4,4] (any common frame x) -> cam_from_ref [...,S,4,4] with view 0 the identity.
at::Tensor cam_from_view0(const at::Tensor& cam_from_x);

// The point source a `points` option names for this model: "head" or "depth" as given, and "auto"
// (the tools' default) resolved to "head" where the model has a point head and "depth" where it has
// none (the learning recipes train without one). Anything else is a trig::Error naming `option`.
std::string resolve_points(const model::TrigModel& net, const std::string& points, const std::string& option = "points");

// Model outputs of a clip of T frames (views time-major) at H×W -> predictions. `points` as above;
// anything else is a trig::Error naming eval.points. gauge: the causal step path's, view 0 of the
// stream's first timestamp (its cam0_from_x [4,4] float64): when defined it fixes the
// gauge instead of this output's view 0; when undefined and given, it is set from this output's view 0.
ClipPrediction prediction_from_outputs(const model::ModelOutputs& out, int64_t frames, int64_t height, int64_t width,
                                       const at::Tensor& frame_index, const std::string& points,
                                       at::Tensor* gauge = nullptr);

// Runs `net` in eval mode (its own mode restored afterwards), under no-grad, on the clip, with the clip's ground-truth rig (and
// trajectory, kFull) as the pose prior when the model has one.
ClipPrediction predict_clip(model::TrigModel& net, const data::Clip& clip, PriorMode prior, const std::string& points,
                            c10::Device device);

}  // namespace trig::infer
