#pragma once
// A segment predictor that returns the ground truth (cameras and depth of the clip, points
// back-projected from them, all float64, confidences 1), for the stream and drive-evaluation tests;
// `transform(k, prediction)` may move segment k's output into another frame. Header-only: it needs
// trig_infer, which the test binaries that include it link.

#include <functional>
#include <memory>

#include "trig/geometry/camera.h"
#include "trig/geometry/transform.h"
#include "trig/infer/stream.h"

namespace trig::test {

class OraclePredictor : public infer::SegmentPredictor {
 public:
  std::function<void(int64_t, infer::ClipPrediction&)> transform;
  infer::ClipPrediction predict(const data::Clip& clip, infer::PriorMode) override {
    const int64_t t = clip.frames(), c = clip.cameras(), h = clip.images.size(3), w = clip.images.size(4);
    infer::ClipPrediction p;
    p.frame_index = at::tensor(clip.frame_indices, at::kLong);
    p.cam_from_ref = data::cam_from_ref(clip);
    p.depth = clip.depth.to(at::kDouble);
    p.points = geometry::points_in_ref_from_depth(p.depth.reshape({t * c, h, w}), clip.intrinsics.reshape({t * c, 3, 3}),
                                                  geometry::invert_rigid(p.cam_from_ref).reshape({t * c, 4, 4}))
                   .reshape({t, c, h, w, 3});
    p.depth_conf = at::ones({t, c, h, w});
    p.points_conf = at::ones({t, c, h, w});
    if (transform) transform(calls_, p);
    ++calls_;
    return p;
  }
  bool has_prior() const override { return true; }

 private:
  int64_t calls_ = 0;
};

// The causal runner's oracle: each segment's session returns every timestamp's ground truth in the
// segment's reference (camera 0 at the segment's first timestamp); `transform(segment, prediction)`
// may move it into another frame.
class OracleStepPredictor : public infer::StepPredictor {
 public:
  std::function<void(int64_t, infer::ClipPrediction&)> transform;
  int64_t sessions = 0;

  class Session : public infer::StepSession {
   public:
    Session(OracleStepPredictor& owner, int64_t index) : owner_(owner), index_(index) {}
    infer::ClipPrediction step(const data::Clip& clip) override {
      const int64_t c = clip.cameras(), h = clip.images.size(3), w = clip.images.size(4);
      const auto world_from_cam = data::world_from_cam(clip)[0];  // [C,4,4]
      if (!world_from_ref_.defined()) world_from_ref_ = world_from_cam[0].clone();
      infer::ClipPrediction p;
      p.frame_index = at::tensor(clip.frame_indices, at::kLong);
      p.cam_from_ref = at::matmul(geometry::invert_rigid(world_from_cam), world_from_ref_).unsqueeze(0);
      p.depth = clip.depth.to(at::kDouble);
      p.points = geometry::points_in_ref_from_depth(p.depth.reshape({c, h, w}), clip.intrinsics.reshape({c, 3, 3}),
                                                    geometry::invert_rigid(p.cam_from_ref).reshape({c, 4, 4}))
                     .reshape({1, c, h, w, 3});
      p.depth_conf = at::ones({1, c, h, w});
      p.points_conf = at::ones({1, c, h, w});
      if (owner_.transform) owner_.transform(index_, p);
      return p;
    }

   private:
    OracleStepPredictor& owner_;
    int64_t index_;
    at::Tensor world_from_ref_;
  };

  std::unique_ptr<infer::StepSession> begin(infer::PriorMode) override { return std::make_unique<Session>(*this, sessions++); }
  bool has_prior() const override { return true; }
};

}  // namespace trig::test
