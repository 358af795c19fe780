#pragma once
// Geometric augmentations of a training clip that keep its geometry exact (docs/learning.md,
// "Augmentations"): every view's depth, intrinsics and pose still describe one rigid world.
//
//   data:
//     augment: {flip_probability: 0.5, cameras: 0}
//
// - Horizontal flip with the rig mirrored (per clip, all views together). Flipping an image about
//   its vertical axis is the camera-frame reflection F = diag(−1, 1, 1); it is the picture of a
//   mirrored world. With the reflection S = diag(1, −1, 1) of the ego frame (x forward, y left, z up;
//   any world reflection would do, this one keeps the vehicle upright and moving forward) and
//   W0 = world_from_ego[0]:
//       ego_from_cam'   = S · ego_from_cam · F
//       world_from_ego' = (W0 · S · W0⁻¹) · world_from_ego · S
//       c_x'            = W − 1 − c_x          (pixel centres at integers, trig/geometry/camera.h)
//   and images and depth are flipped along the width. Every product above has determinant +1, so the
//   poses stay rigid, and world'_from_cam' = M · world_from_cam · F with M the world mirror: a point
//   seen at (u, v) with depth z is seen at (W − 1 − u, v) with depth z, in every view. The cameras keep
//   their order and names: after the flip the "front_left" stream looks to the right, and the prior
//   gives the model those mirrored extrinsics.
// - Random camera subsets: camera 0 (the reference) and `cameras − 1` of the others, drawn per clip
//   and kept in their order. A selection, so exact; the clip keeps a fixed size for batching.
// Colour jitter (transforms.h) changes no geometry. Perturbing the rig without re-rendering would
// not be exact and is left to the prior's own dropout (model.prior).

#include <ATen/ATen.h>

#include <cstdint>
#include <vector>

#include "trig/data/scene.h"

namespace trig::data {

struct AugmentOptions {
  double flip_probability = 0.0;  // per clip
  int64_t cameras = 0;            // views per frame after a random subset (>= 2); 0 = all cameras
  template <class V>
  void visit(V&& v) {
    v("flip_probability", flip_probability);
    v("cameras", cameras);
  }
  void check() const;
};

// The clip mirrored as above (a new clip; the input is not modified).
Clip mirror_clip(const Clip& clip);

// The clip restricted to the given camera indices (into clip's cameras), in that order.
Clip select_clip_cameras(const Clip& clip, const std::vector<int64_t>& cameras);

// Applies the augmentations of `options`, drawn from `generator` (flip first, then the subset).
Clip augment_clip(const Clip& clip, const AugmentOptions& options, at::Generator generator);

}  // namespace trig::data
