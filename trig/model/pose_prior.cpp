#include "trig/model/pose_prior.h"

#include "trig/core/config.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/pose_encoding.h"
#include "trig/geometry/transform.h"

namespace trig::model {

PriorType parse_prior_type(const std::string& name) {
  check_choice(name, {"none", "decoupled", "entangled"}, "prior.type");
  if (name == "decoupled") return PriorType::kDecoupled;
  if (name == "entangled") return PriorType::kEntangled;
  return PriorType::kNone;
}

std::string prior_type_name(PriorType type) {
  switch (type) {
    case PriorType::kDecoupled: return "decoupled";
    case PriorType::kEntangled: return "entangled";
    default: return "none";
  }
}

PreparedPrior prepare_prior(const at::Tensor& cam_from_ref, const at::Tensor& intrinsics, int64_t height,
                            int64_t width, int64_t cameras, const std::string& scale_reference,
                            const at::Tensor& given_scale) {
  TORCH_CHECK(cam_from_ref.dim() == 4 && cam_from_ref.size(-1) == 4, "prepare_prior: cam_from_ref must be [B,S,4,4], got ",
              cam_from_ref.sizes());
  TORCH_CHECK(intrinsics.dim() == 4 && intrinsics.size(0) == cam_from_ref.size(0) && intrinsics.size(1) == cam_from_ref.size(1),
              "prepare_prior: intrinsics must be [B,S,3,3] matching cam_from_ref, got ", intrinsics.sizes());
  const auto pose = geometry::to_homogeneous(cam_from_ref);
  const auto scale = given_scale.defined() ? given_scale.to(pose.options())
                                           : geometry::scale_of(pose, cameras, scale_reference);  // [B]
  auto normalised = pose.clone();
  normalised.narrow(-2, 0, 3).select(-1, 3).div_(scale.view({-1, 1, 1}));
  return {geometry::pose_encoding_from_extrinsics(normalised, intrinsics, height, width), scale};
}

at::Tensor sample_prior_keep_mask(int64_t batch, double drop_probability, c10::optional<at::Generator> generator) {
  TORCH_CHECK(drop_probability >= 0 && drop_probability <= 1, "prior dropout must be in [0, 1], got ", drop_probability);
  return at::rand({batch}, generator, at::kDouble) >= drop_probability;
}

}  // namespace trig::model
