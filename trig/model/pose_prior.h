#pragma once
// Camera pose priors (DESIGN §1.3, §4.3; paper §Decoupled Pose Encoding; related_work.md §1).
//
// A prior is the known pose of every view: cam_from_ref [B,S,4,4] (metric; the reference is view
// (t=0,c=0)) with intrinsics [B,S,3,3] for an H×W input; views are time-major, s = t·C + c.
// prepare_prior divides translations by the clip scale s (DESIGN §4.3) and encodes each view as VGGT's
// 9-d absT_quaR_FoV. The aggregator then embeds it in one of two ways:
//  - decoupled (TRIG): z_traj[t] = traj_encoder(enc[t][0]), z_rig[c] = rig_encoder(enc[0][c]) (one
//    Linear(9→D) each, paper appendix), z_geo[t][c] = z_traj[t] + z_rig[c];
//  - entangled (OmniVGGT): z[k] = pose_embeddings[k](enc), one Linear(9→D) per injection site.
// Either is added to the camera token through a zero-initialised Linear(D→D) adapter per injection
// site (`camera_adapters.{k}`): at the input and after every frame-attention block. Views without a
// prior (dropped, or none given) still get the adapter's bias, as in OmniVGGT.

#include <ATen/ATen.h>

#include <string>

namespace trig::model {

enum class PriorType { kNone, kDecoupled, kEntangled };

PriorType parse_prior_type(const std::string& name);  // "none" | "decoupled" | "entangled"
std::string prior_type_name(PriorType type);

struct PreparedPrior {
  at::Tensor pose_encoding;  // [B,S,9], translations divided by `scale`
  at::Tensor scale;          // [B], the clip scale s
};

// cam_from_ref [B,S,4,4] (or [B,S,3,4]), intrinsics [B,S,3,3] of the H×W model input; `cameras` per
// frame and the scale reference ("clip" | "rig", geometry::scale_of). scale [B]: use this scale
// instead (the causal step path's, fixed at the anchor).
PreparedPrior prepare_prior(const at::Tensor& cam_from_ref, const at::Tensor& intrinsics, int64_t height,
                            int64_t width, int64_t cameras = 1, const std::string& scale_reference = "clip",
                            const at::Tensor& scale = {});

// Prior dropout for training: a [B] bool mask, true = keep the clip's prior, each clip dropped with
// probability `drop_probability` (drawn from the given generator, or the default one).
at::Tensor sample_prior_keep_mask(int64_t batch, double drop_probability, c10::optional<at::Generator> generator = c10::nullopt);

}  // namespace trig::model
