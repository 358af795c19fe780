#pragma once
// Clip sampling (DESIGN §5.5): clips of T frames × all (or a configured subset of) cameras from the
// scenes of one or several datasets.
//  - enumerate_clips: every clip of every scene in order, starts `clip_stride` apart (0 = T·frame_stride,
//    i.e. non-overlapping, as the evaluation protocol uses);
//  - MixtureSampler: an endless training stream; sample k is a pure function of (seed, k): a dataset by
//    weight, then a clip uniformly among that dataset's clips — so the order does not depend on how
//    many loader threads run, and a run can resume at any k.

#include <cstdint>
#include <string>
#include <vector>

#include "trig/data/scene.h"
#include "trig/data/transforms.h"

namespace trig::data {

struct ClipOptions {
  int64_t frames = 4;        // T
  int64_t frame_stride = 1;  // scene frames between consecutive clip frames (the scenes are at 2 Hz)
  int64_t clip_stride = 0;   // scene frames between clip starts; 0 = frames·frame_stride (non-overlapping)
  std::vector<std::string> cameras;  // subset by name, in this order; empty = all, in the scene's order
  // Training only (MixtureSampler): each clip's frame stride drawn uniformly from this list in place of
  // frame_stride, so the ego moves 0×, 1×, 2×… a scene step between frames and the length of the
  // motion must come from the images (docs/learning.md, "The step length"). 0 is a stationary ego:
  // the same frame repeated. Empty = frame_stride.
  std::vector<int64_t> frame_strides;
  template <class V>
  void visit(V&& v) {
    v("frames", frames);
    v("frame_stride", frame_stride);
    v("clip_stride", clip_stride);
    v("cameras", cameras);
    v("frame_strides", frame_strides);
  }
  void check() const;
};

struct ClipRef {
  int64_t dataset = 0;  // index into the sampler's datasets
  int64_t scene = 0;    // index into that dataset's scenes
  std::vector<int64_t> frames;   // scene frame indices
  std::vector<int64_t> cameras;  // scene camera indices
};

// Camera indices of `options.cameras` in `scene` (trig::Error naming a missing camera).
std::vector<int64_t> select_cameras(const Scene& scene, const ClipOptions& options);

// All clips of the scenes, scene by scene, starts clip_stride apart; scenes shorter than one clip
// contribute none.
std::vector<ClipRef> enumerate_clips(const std::vector<ScenePtr>& scenes, const ClipOptions& options, int64_t dataset = 0);

class MixtureSampler {
 public:
  // datasets[i] are the scenes of dataset i, drawn with probability weights[i] / Σ weights.
  MixtureSampler(std::vector<std::vector<ScenePtr>> datasets, std::vector<double> weights, ClipOptions options,
                 uint64_t seed);
  ClipRef sample(int64_t index) const;
  const std::vector<std::vector<ScenePtr>>& datasets() const { return datasets_; }
  // Clips of a dataset at the first frame stride drawn.
  int64_t num_clips(int64_t dataset) const { return static_cast<int64_t>(clips_.front()[dataset].size()); }

 private:
  std::vector<std::vector<ScenePtr>> datasets_;
  std::vector<double> cumulative_;
  // Every overlapping clip start (stride 1) per dataset, once per frame stride drawn (frame_strides, or
  // frame_stride alone): clips_[stride][dataset].
  std::vector<std::vector<std::vector<ClipRef>>> clips_;
  uint64_t seed_;
};

// Reads and resizes the views of a clip (DESIGN §5.1). Errors name dataset/scene/frame/camera.
Clip load_clip(const Scene& scene, const ClipRef& ref, const ResizeOptions& resize);

// A deterministic 64-bit hash of (seed, index, salt) (SplitMix64), for per-sample random streams.
uint64_t mix_seed(uint64_t seed, uint64_t index, uint64_t salt = 0);

}  // namespace trig::data
