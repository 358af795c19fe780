#include "trig/data/pipeline.h"

#include <spdlog/spdlog.h>

#include "trig/core/error.h"
#include "trig/geometry/camera.h"

namespace trig::data {

void DatasetEntry::check() const {
  TRIG_CHECK(!type.empty(), "", "type", "a dataset needs a reader type");
  TRIG_CHECK(!root.empty(), "", "root", "a dataset needs a root folder");
  TRIG_CHECK(weight >= 0, "", "weight", "must be >= 0, got ", weight);
  TRIG_CHECK(max_scenes >= 0, "", "max_scenes", "must be >= 0");
}

std::vector<std::vector<ScenePtr>> open_datasets(const DataOptions& options) {
  TRIG_CHECK(!options.datasets.empty(), "", "data.datasets", "no datasets configured");
  std::vector<std::vector<ScenePtr>> out;
  for (size_t i = 0; i < options.datasets.size(); ++i) {
    const auto& d = options.datasets[i];
    ReaderOptions ro;
    ro.type = d.type;
    ro.root = d.root;
    ro.split = d.split;
    ro.max_scenes = d.max_scenes;
    try {
      out.push_back(open_scenes(ro));
    } catch (const Error& e) {
      throw Error(e.file(), "data.datasets[" + std::to_string(i) + "] (" + d.type + ")" +
                                (e.field().empty() ? "" : "." + e.field()),
                  e.reason());
    }
    spdlog::info("data: {} scene(s) of {} from {}", out.back().size(), d.type, d.root);
  }
  return out;
}

void check_rig(const Clip& clip) {
  if (clip.cameras() < 2) return;
  try {
    (void)geometry::rig_scale(cam_from_ref(clip), clip.cameras());
  } catch (const c10::Error& e) {
    TRIG_FAIL(clip.dataset + "/" + clip.scene, "ego_from_cam", e.what_without_backtrace(),
              " (frames ", clip.frame_indices.empty() ? -1 : clip.frame_indices.front(), "...; loader.skip_bad_samples "
              "drops such clips with a warning)");
  }
}

namespace {
// data.resize with a stage's size (patch, padding and decoding as data.resize says).
ResizeOptions stage_resize(const DataOptions& options, const ResizeStage& stage) {
  ResizeOptions resize = options.resize;
  resize.width = stage.width;
  resize.height = stage.height;
  return resize;
}
}  // namespace

void check_progressive(const DataOptions& options) {
  double previous = 0;
  for (size_t i = 0; i < options.progressive.size(); ++i) {
    const auto& stage = options.progressive[i];
    const std::string key = detail::cat("data.progressive[", i, "]");
    TRIG_CHECK(stage.until > previous && stage.until <= 1, "", key, "until must be in (", previous,
               ", 1] (a fraction of the steps, increasing from stage to stage), got ", stage.until);
    previous = stage.until;
    try {
      stage_resize(options, stage).check();
    } catch (const Error& e) {
      TRIG_FAIL("", key, e.what());
    }
  }
}

ResizeOptions resize_at_step(const DataOptions& options, int64_t step, int64_t steps) {
  for (const auto& stage : options.progressive) {
    if (static_cast<double>(step) < stage.until * static_cast<double>(steps)) return stage_resize(options, stage);
  }
  return options.resize;
}

std::unique_ptr<ClipLoader> make_training_loader(const DataOptions& options, int64_t first, int64_t rank, int64_t world_size,
                                                 bool check_rig, int64_t samples_per_step, int64_t steps) {
  TRIG_CHECK(world_size >= 1 && rank >= 0 && rank < world_size, "", "rank", "rank ", rank, " outside a world of ", world_size);
  check_progressive(options);
  TRIG_CHECK(options.progressive.empty() || (samples_per_step >= 1 && steps >= 1), "", "data.progressive",
             "a progressive schedule needs the run's step count and clips per step (given ", steps, " and ",
             samples_per_step, ")");
  auto datasets = open_datasets(options);
  std::vector<double> weights;
  for (const auto& d : options.datasets) weights.push_back(d.weight);
  auto sampler = std::make_shared<MixtureSampler>(datasets, weights, options.clip, static_cast<uint64_t>(options.seed));
  const auto jitter = options.jitter;
  const auto augment = options.augment;
  augment.check();
  const auto seed = static_cast<uint64_t>(options.seed);
  const auto sizes = options;  // for resize_at_step (the datasets' entries come along, a few strings)
  auto produce = [sampler, sizes, samples_per_step, steps, jitter, augment, seed, rank, world_size, check_rig](int64_t j) {
    const int64_t k = j * world_size + rank;
    const auto ref = sampler->sample(k);
    const auto input = resize_at_step(sizes, k / samples_per_step, steps);
    auto clip = load_clip(*sampler->datasets()[ref.dataset][ref.scene], ref, input);
    if (augment.flip_probability > 0 || augment.cameras > 0)
      clip = augment_clip(clip, augment, at::make_generator<at::CPUGeneratorImpl>(mix_seed(seed, k, 5)));
    if (check_rig) data::check_rig(clip);
    if (jitter.probability > 0) {
      clip.images = color_jitter(clip.images, jitter, at::make_generator<at::CPUGeneratorImpl>(mix_seed(seed, k, 3)));
    }
    return clip;
  };
  return std::make_unique<ClipLoader>(produce, -1, options.loader, first);
}

std::unique_ptr<ClipLoader> make_evaluation_loader(const DataOptions& options) {
  TRIG_CHECK(options.progressive.empty(), "", "progressive",
             "progressive resizing is for training; an evaluation or validation set takes one size (resize)");
  TRIG_CHECK(options.clip.frame_strides.empty(), "", "clip.frame_strides",
             "drawn strides are for training; an evaluation or validation set takes one (clip.frame_stride)");
  auto datasets = std::make_shared<std::vector<std::vector<ScenePtr>>>(open_datasets(options));
  auto clips = std::make_shared<std::vector<ClipRef>>();
  for (size_t i = 0; i < datasets->size(); ++i) {
    const auto part = enumerate_clips((*datasets)[i], options.clip, static_cast<int64_t>(i));
    clips->insert(clips->end(), part.begin(), part.end());
  }
  const auto resize = options.resize;
  auto produce = [datasets, clips, resize](int64_t k) {
    const auto& ref = (*clips)[k];
    return load_clip(*(*datasets)[ref.dataset][ref.scene], ref, resize);
  };
  return std::make_unique<ClipLoader>(produce, static_cast<int64_t>(clips->size()), options.loader);
}

}  // namespace trig::data
