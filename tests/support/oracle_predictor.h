#pragma once
// A segment predictor that returns the ground truth (cameras and depth of the clip, points
// back-projected from them, all float64, confidences 1), for the stream and drive-evaluation tests;
// `transform(k, prediction)` may move segment k's output into another frame. Header-only: it needs
// trig_infer, which the test binaries that include it link.

#include <functional>

#include "trig/geometry/camera.h"
#include "trig/geometry/transform.h"
#include "trig/infer/stream.h"

namespace trig::test {

class OraclePredictor : public infer::SegmentPredictor {
 public:
  std::function<void(int64_t, infer::ClipPrediction&)> transform;
  infer::ClipPrediction predict(const data::Clip& clip, bool) override {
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
  bool metric(bool use_prior) const override { return use_prior; }
  bool has_prior() const override { return true; }

 private:
  int64_t calls_ = 0;
};

}  // namespace trig::test
