#include "trig/data/augment.h"

#include <algorithm>
#include <numeric>

#include "trig/core/error.h"
#include "trig/geometry/transform.h"

namespace trig::data {

void AugmentOptions::check() const {
  TRIG_CHECK(flip_probability >= 0 && flip_probability <= 1, "", "flip_probability", "must be in [0, 1], got ",
             flip_probability);
  TRIG_CHECK(cameras == 0 || cameras >= 2, "", "cameras",
             "must be 0 (all cameras) or >= 2 (the rig scale needs camera 0 and another), got ", cameras);
}

Clip mirror_clip(const Clip& clip) {
  const auto opts = at::TensorOptions().dtype(at::kDouble);
  const auto camera_flip = at::diag(at::tensor({-1.0, 1.0, 1.0, 1.0}, opts));  // F
  const auto ego_flip = at::diag(at::tensor({1.0, -1.0, 1.0, 1.0}, opts));     // S
  Clip out = clip;
  const auto ego_from_cam = clip.ego_from_cam.to(at::kDouble), world_from_ego = clip.world_from_ego.to(at::kDouble);
  const auto w0 = world_from_ego[0];
  const auto world_mirror = w0.matmul(ego_flip).matmul(at::linalg_inv(w0));  // M = W0·S·W0⁻¹
  out.ego_from_cam = ego_flip.matmul(ego_from_cam).matmul(camera_flip).to(clip.ego_from_cam.scalar_type());
  out.world_from_ego = world_mirror.matmul(world_from_ego).matmul(ego_flip).to(clip.world_from_ego.scalar_type());
  // M·(W·E)·S·S·E'·F = M·world_from_cam·F: each view's own pose mirrors the same way (S² = I).
  if (clip.world_from_cam.defined())
    out.world_from_cam = world_mirror.matmul(clip.world_from_cam.to(at::kDouble)).matmul(camera_flip).to(clip.world_from_cam.scalar_type());
  const int64_t w = clip.images.size(-1);
  out.images = clip.images.flip({-1});
  out.depth = clip.depth.defined() ? clip.depth.flip({-1}) : clip.depth;
  out.intrinsics = clip.intrinsics.clone();
  auto cx = out.intrinsics.select(-2, 0).select(-1, 2);
  cx.copy_(static_cast<double>(w - 1) - clip.intrinsics.select(-2, 0).select(-1, 2));
  // u' = (w − 1) − u with x' = −x: u' = fx·x'/z − s·y/z + (w − 1 − cx), so the skew changes sign too.
  out.intrinsics.select(-2, 0).select(-1, 1).neg_();
  return out;
}

Clip select_clip_cameras(const Clip& clip, const std::vector<int64_t>& cameras) {
  TRIG_CHECK(!cameras.empty(), clip.dataset + "/" + clip.scene, "cameras", "an empty camera subset");
  for (const auto c : cameras)
    TRIG_CHECK(c >= 0 && c < clip.cameras(), clip.dataset + "/" + clip.scene, "cameras", "camera ", c, " outside the clip's ",
               clip.cameras());
  const auto index = at::tensor(cameras, at::kLong);
  Clip out = clip;
  out.images = clip.images.index_select(1, index);
  out.depth = clip.depth.defined() ? clip.depth.index_select(1, index) : clip.depth;
  out.intrinsics = clip.intrinsics.index_select(1, index);
  out.ego_from_cam = clip.ego_from_cam.index_select(0, index);
  if (clip.world_from_cam.defined()) out.world_from_cam = clip.world_from_cam.index_select(1, index);
  out.camera_names.clear();
  for (const auto c : cameras)
    if (c < static_cast<int64_t>(clip.camera_names.size())) out.camera_names.push_back(clip.camera_names[c]);
  return out;
}

Clip augment_clip(const Clip& clip, const AugmentOptions& options, at::Generator generator) {
  Clip out = clip;
  // One draw for the flip and one per camera, always, so that a clip's subset does not depend on
  // whether it was flipped.
  const int64_t c_count = clip.cameras();
  const auto u = at::rand({1 + c_count}, generator, at::kDouble);
  if (options.flip_probability > 0 && u[0].item<double>() < options.flip_probability) out = mirror_clip(out);
  if (options.cameras > 0 && options.cameras < c_count) {
    // Camera 0 stays; the others are ranked by their draw and the first cameras − 1 kept, in order.
    std::vector<int64_t> others(c_count - 1);
    std::iota(others.begin(), others.end(), 1);
    const auto keys = u.slice(0, 2, 1 + c_count);
    std::stable_sort(others.begin(), others.end(),
                     [&](int64_t a, int64_t b) { return keys[a - 1].item<double>() < keys[b - 1].item<double>(); });
    std::vector<int64_t> keep{0};
    keep.insert(keep.end(), others.begin(), others.begin() + (options.cameras - 1));
    std::sort(keep.begin(), keep.end());
    out = select_clip_cameras(out, keep);
  }
  return out;
}

}  // namespace trig::data
