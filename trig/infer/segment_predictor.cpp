#include "trig/infer/segment_predictor.h"

#include <optional>

#include "trig/core/compat.h"
#include "trig/core/error.h"
#include "trig/geometry/transform.h"

namespace trig::infer {

ModelPredictor::ModelPredictor(model::TrigModel& net, std::string points, c10::Device device, bool bf16)
    : net_(net), points_(std::move(points)), device_(device), bf16_(bf16) {
  TRIG_CHECK(!bf16 || device.is_cuda(), "", "--bf16", "bf16 autocast needs --device cuda");
}

ClipPrediction ModelPredictor::predict(const data::Clip& segment, PriorMode prior) {
  const compat::CudaAutocastGuard autocast(bf16_);
  return predict_clip(net_, segment, prior, points_, device_);
}


namespace {

// One causal segment's step path through TrigModel::step: the stream state is allocated at the first
// timestamp (its camera count and size), and the gauge (the predicted camera 0 of that timestamp)
// fixes the frame every later timestamp is expressed in, as predict_clip's view 0 does for a clip.
class ModelStepSession : public StepSession {
 public:
  ModelStepSession(model::TrigModel& net, const std::string& points, c10::Device device, bool bf16, PriorMode prior)
      : net_(net), points_(points), device_(device), bf16_(bf16), prior_(prior) {}

  ClipPrediction step(const data::Clip& clip) override {
    TRIG_CHECK(clip.frames() == 1, clip.scene, "stream", "a causal step takes one timestamp, got ", clip.frames());
    const int64_t C = clip.cameras(), H = clip.images.size(3), W = clip.images.size(4);
    const compat::CudaAutocastGuard autocast(bf16_);
    at::NoGradGuard no_grad;
    if (!state_) state_ = std::make_unique<model::StreamState>(net_->begin_stream(1, C, H, W));
    std::optional<model::PriorInputs> prior;
    if (prior_ == PriorMode::kFull && model_takes_prior(net_)) {
      // Relative to the segment's anchor: camera 0 at its first timestamp.
      const auto world_from_cam = data::world_from_cam(clip)[0];  // [C,4,4]
      if (!world_from_ref_.defined()) world_from_ref_ = world_from_cam[0].clone();
      const auto cam_from_ref = at::matmul(geometry::invert_rigid(world_from_cam), world_from_ref_);
      prior = model::PriorInputs{cam_from_ref.unsqueeze(0).to(device_, at::kFloat),
                                 clip.intrinsics.reshape({1, C, 3, 3}).to(device_, at::kFloat), true};
    } else if (prior_ == PriorMode::kRig) {
      prior = prior_inputs(net_, clip, PriorMode::kRig, device_);
    }
    const auto out = net_->step(clip.images.reshape({1, C, 3, H, W}).to(device_), *state_, prior);
    return prediction_from_outputs(out, 1, H, W, at::tensor(clip.frame_indices, at::kLong), points_, &gauge_);
  }

  int64_t cache_bytes() const override { return state_ ? state_->cache_bytes() : 0; }

 private:
  model::TrigModel& net_;
  std::string points_;
  c10::Device device_;
  bool bf16_;
  PriorMode prior_;
  std::unique_ptr<model::StreamState> state_;
  at::Tensor world_from_ref_, gauge_;
};

}  // namespace

CausalModelPredictor::CausalModelPredictor(model::TrigModel& net, std::string points, c10::Device device, bool bf16)
    : net_(net), points_(std::move(points)), device_(device), bf16_(bf16) {
  TRIG_CHECK(!bf16 || device.is_cuda(), "", "--bf16", "bf16 autocast needs --device cuda");
  TRIG_CHECK(net->options().causal.enabled, "", "--stream-mode",
             "causal needs a causal model (model.causal.enabled: true, e.g. scripts/train_causal.sh); this one is not: use "
             "--stream-mode chunked");
}

std::unique_ptr<StepSession> CausalModelPredictor::begin(PriorMode prior) {
  return std::make_unique<ModelStepSession>(net_, points_, device_, bf16_, has_prior() ? prior : PriorMode::kNone);
}

int64_t CausalModelPredictor::window() const { return net_->options().causal.window; }

}  // namespace trig::infer
