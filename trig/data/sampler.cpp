#include "trig/data/sampler.h"

#include <algorithm>
#include <numeric>

#include "trig/core/error.h"
#include "trig/geometry/transform.h"

namespace trig::data {

void ClipOptions::check() const {
  TRIG_CHECK(frames >= 1, "", "frames", "must be >= 1, got ", frames);
  TRIG_CHECK(frame_stride >= 1, "", "frame_stride", "must be >= 1, got ", frame_stride);
  TRIG_CHECK(clip_stride >= 0, "", "clip_stride", "must be >= 0, got ", clip_stride);
  for (const auto s : frame_strides) TRIG_CHECK(s >= 0, "", "frame_strides", "every stride must be >= 0, got ", s);
}

uint64_t mix_seed(uint64_t seed, uint64_t index, uint64_t salt) {
  uint64_t z = seed + 0x9e3779b97f4a7c15ULL * (index + 1) + 0xbf58476d1ce4e5b9ULL * salt;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

std::vector<int64_t> select_cameras(const Scene& scene, const ClipOptions& options) {
  const auto& cams = scene.info().cameras;
  std::vector<int64_t> out;
  if (options.cameras.empty()) {
    out.resize(cams.size());
    std::iota(out.begin(), out.end(), 0);
    return out;
  }
  for (const auto& name : options.cameras) {
    const auto it = std::find_if(cams.begin(), cams.end(), [&](const CameraInfo& c) { return c.name == name; });
    TRIG_CHECK(it != cams.end(), scene.info().dataset + "/" + scene.info().scene, "cameras",
               "no camera named '", name, "'");
    out.push_back(it - cams.begin());
  }
  return out;
}

namespace {
// The callers check the options (a training stride drawn from frame_strides may be 0).
std::vector<ClipRef> clips_of(const std::vector<ScenePtr>& scenes, const ClipOptions& o, int64_t dataset, int64_t stride) {
  std::vector<ClipRef> out;
  const int64_t span = (o.frames - 1) * o.frame_stride + 1;  // a stride of 0 (a stationary ego) spans one frame
  for (size_t s = 0; s < scenes.size(); ++s) {
    const auto cams = select_cameras(*scenes[s], o);
    const int64_t n = static_cast<int64_t>(scenes[s]->info().frames.size());
    for (int64_t start = 0; start + span <= n; start += stride) {
      ClipRef ref{dataset, static_cast<int64_t>(s), {}, cams};
      for (int64_t t = 0; t < o.frames; ++t) ref.frames.push_back(start + t * o.frame_stride);
      out.push_back(std::move(ref));
    }
  }
  return out;
}
}  // namespace

std::vector<ClipRef> enumerate_clips(const std::vector<ScenePtr>& scenes, const ClipOptions& o, int64_t dataset) {
  o.check();
  const int64_t stride = o.clip_stride > 0 ? o.clip_stride : o.frames * o.frame_stride;
  return clips_of(scenes, o, dataset, stride);
}

MixtureSampler::MixtureSampler(std::vector<std::vector<ScenePtr>> datasets, std::vector<double> weights,
                               ClipOptions options, uint64_t seed)
    : datasets_(std::move(datasets)), seed_(seed) {
  TRIG_CHECK(!datasets_.empty(), "", "datasets", "no datasets to sample from");
  TRIG_CHECK(weights.size() == datasets_.size(), "", "weights", "one weight per dataset expected (", datasets_.size(),
             "), got ", weights.size());
  options.check();
  std::vector<int64_t> strides = options.frame_strides;
  if (strides.empty()) strides.push_back(options.frame_stride);
  clips_.resize(strides.size());
  for (size_t k = 0; k < strides.size(); ++k) {
    auto o = options;
    o.frame_stride = strides[k];
    for (size_t i = 0; i < datasets_.size(); ++i)
      clips_[k].push_back(clips_of(datasets_[i], o, static_cast<int64_t>(i), options.clip_stride > 0 ? options.clip_stride : 1));
  }
  double total = 0;
  for (size_t i = 0; i < datasets_.size(); ++i) {
    TRIG_CHECK(weights[i] >= 0 && std::isfinite(weights[i]), "", "weights", "weight ", i, " must be >= 0");
    // A dataset too short for one clip (at any stride) cannot be drawn.
    bool any = false;
    for (const auto& by_dataset : clips_) any |= !by_dataset[i].empty();
    total += any ? weights[i] : 0.0;
    cumulative_.push_back(total);
  }
  TRIG_CHECK(total > 0, "", "datasets", "no dataset has a scene long enough for a ", options.frames, "-frame clip");
}

ClipRef MixtureSampler::sample(int64_t index) const {
  const uint64_t a = mix_seed(seed_, static_cast<uint64_t>(index), 1);
  const uint64_t b = mix_seed(seed_, static_cast<uint64_t>(index), 2);
  const double u = (a >> 11) * (1.0 / 9007199254740992.0);  // [0,1) from 53 bits
  const double target = u * cumulative_.back();
  size_t d = std::upper_bound(cumulative_.begin(), cumulative_.end(), target) - cumulative_.begin();
  d = std::min(d, cumulative_.size() - 1);
  auto drawable = [&](size_t dataset) {
    for (const auto& by_dataset : clips_)
      if (!by_dataset[dataset].empty()) return true;
    return false;
  };
  while (!drawable(d)) d = (d + 1) % cumulative_.size();
  // The stride from a third stream (one stride: none drawn, so the samples are those of frame_stride);
  // a stride too long for this dataset's scenes gives way to the next one.
  size_t k = clips_.size() == 1 ? 0 : mix_seed(seed_, static_cast<uint64_t>(index), 3) % clips_.size();
  while (clips_[k][d].empty()) k = (k + 1) % clips_.size();
  return clips_[k][d][b % clips_[k][d].size()];
}

Clip load_clip(const Scene& scene, const ClipRef& ref, const ResizeOptions& resize) {
  const auto& info = scene.info();
  const int64_t t_count = static_cast<int64_t>(ref.frames.size()), c_count = static_cast<int64_t>(ref.cameras.size());
  Clip clip;
  clip.dataset = info.dataset;
  clip.scene = info.scene;
  clip.frame_indices = ref.frames;
  std::vector<at::Tensor> images, depth, intrinsics, ego, world, views;
  for (int64_t c : ref.cameras) {
    clip.camera_names.push_back(info.cameras[c].name);
    ego.push_back(geometry::to_tensor(info.cameras[c].ego_from_cam));
  }
  for (int64_t t : ref.frames) {
    const auto& frame = info.frames[t];
    clip.timestamps_us.push_back(frame.timestamp_us);
    world.push_back(geometry::to_tensor(frame.world_from_ego));
    for (int64_t c : ref.cameras) {
      views.push_back(geometry::to_tensor(world_from_cam(info, t, c)));
      try {
        auto view = scene.model_view(t, c, resize);
        images.push_back(view.image);
        depth.push_back(view.depth.defined() ? view.depth : at::zeros({resize.height, resize.width}));
        auto k = at::empty({3, 3}, at::kDouble);
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j) k[i][j] = view.K(i, j);
        intrinsics.push_back(k);
      } catch (const Error& e) {
        throw Error(e.file(), e.field(), scene.where(t, c) + ": " + e.reason());
      } catch (const c10::Error& e) {
        throw Error("", "", scene.where(t, c) + ": " + e.what_without_backtrace());
      }
    }
  }
  const auto h = images.front().size(1), w = images.front().size(2);
  clip.images = at::stack(images).view({t_count, c_count, 3, h, w});
  clip.depth = at::stack(depth).view({t_count, c_count, h, w});
  clip.intrinsics = at::stack(intrinsics).view({t_count, c_count, 3, 3});
  clip.ego_from_cam = at::stack(ego);
  clip.world_from_ego = at::stack(world);
  clip.world_from_cam = at::stack(views).view({t_count, c_count, 4, 4});
  return clip;
}

}  // namespace trig::data
