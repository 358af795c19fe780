#pragma once
// The `data:` section of a config and the pipeline it builds: datasets (reader type, root, weight)
// → scenes → a seeded MixtureSampler (training) or the ordered clip list (evaluation) → load_clip
// (+ colour jitter for training) → ClipLoader.
//
//   data:
//     seed: 0
//     datasets:
//       - {type: prepared, root: demo_out/synthetic, weight: 1.0}
//     clip: {frames: 4, frame_stride: 1}
//     resize: {width: 518, height: 294}
//     jitter: {probability: 0.0}
//     augment: {flip_probability: 0.0, cameras: 0}   (trig/data/augment.h; training only)
//     loader: {workers: 2, prefetch: 4, skip_bad_samples: false}
//     progressive: [{until: 0.5, width: 112, height: 70}]   (training only; default none)

#include <memory>
#include <string>
#include <vector>

#include "trig/data/augment.h"
#include "trig/data/loader.h"
#include "trig/data/sampler.h"
#include "trig/data/transforms.h"

namespace trig::data {

struct DatasetEntry {
  std::string type = "prepared";
  std::string root;
  std::string split;
  double weight = 1.0;
  int64_t max_scenes = 0;
  template <class V>
  void visit(V&& v) {
    v("type", type);
    v("root", root);
    v("split", split);
    v("weight", weight);
    v("max_scenes", max_scenes);
  }
  void check() const;
};

// One stage of progressive resizing (data.progressive; training only): the steps before until ×
// train.steps take their clips at width × height, and after the last stage the run trains at
// data.resize. Small inputs make the early, coarse steps cheap (EfficientNetV2's progressive
// learning, fast.ai's progressive resizing); the ViT and the heads take any multiple of the patch.
struct ResizeStage {
  double until = 0;  // fraction of the run's steps in (0, 1], increasing from stage to stage
  int64_t width = 0, height = 0;
  template <class V>
  void visit(V&& v) {
    v("until", until);
    v("width", width);
    v("height", height);
  }
};

struct DataOptions {
  int64_t seed = 0;
  std::vector<DatasetEntry> datasets;
  ClipOptions clip;
  ResizeOptions resize;
  ColorJitterOptions jitter;
  AugmentOptions augment;
  LoaderOptions loader;
  std::vector<ResizeStage> progressive;
  template <class V>
  void visit(V&& v) {
    v("seed", seed);
    v("datasets", datasets);
    v("clip", clip);
    v("resize", resize);
    v("jitter", jitter);
    v("augment", augment);
    v("loader", loader);
    v("progressive", progressive);
  }
};

// The input size of the clips of training step `step` of a run of `steps` steps: the first stage of
// options.progressive with step < until × steps, else options.resize. Throws trig::Error naming
// data.progressive[i] for a stage out of order, outside (0, 1] or not a multiple of the patch.
ResizeOptions resize_at_step(const DataOptions& options, int64_t step, int64_t steps);
void check_progressive(const DataOptions& options);

// Opens every dataset's scenes (trig::Error naming the dataset entry on failure).
std::vector<std::vector<ScenePtr>> open_datasets(const DataOptions& options);

// Throws trig::Error naming the clip's dataset/scene when its rig has no metric scale (cameras 1..C−1
// at frame 0 within 1 mm of camera 0 on average: coincident centres or invalid poses;
// geometry::rig_scale). A training stream made with check_rig checks every clip (the trainer asks
// for it when its targets use the rig scale), so loader.skip_bad_samples drops such clips with a
// warning instead of the step failing on them.
void check_rig(const Clip& clip);

// The endless training stream: sample k = load_clip(sampler.sample(k)), then the geometric
// augmentations and the colour jitter, each seeded by (seed, k). With several ranks, rank r reads
// the disjoint shard k = j·world_size + r (j = 0, 1, …), so that the ranks together read exactly the
// single-process stream. `first` is the first j (resume). Sample k belongs to step
// k / samples_per_step of a run of `steps` steps, which data.progressive needs (resize_at_step).
std::unique_ptr<ClipLoader> make_training_loader(const DataOptions& options, int64_t first = 0, int64_t rank = 0,
                                                 int64_t world_size = 1, bool check_rig = false,
                                                 int64_t samples_per_step = 1, int64_t steps = 0);

// Every clip of every dataset once, in order (non-overlapping by default), for evaluation.
std::unique_ptr<ClipLoader> make_evaluation_loader(const DataOptions& options);

}  // namespace trig::data
