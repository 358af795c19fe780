#pragma once
// Scene::model_view (a reader's fast path: resize while decoding, LiDAR binned onto the input grid)
// against the reference path to_model_input(image(), depth(), K) on the same view (issue bound of
// DESIGN §5.4's pixels: mean absolute difference < 1 and max < 16 8-bit levels; K and depth identical).
// With reduced_decode off, the only difference left is float rounding between io::resample_bicubic_aa
// and at::_upsample_bicubic2d_aa, so the bound tightens to 0.01 levels.

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <iostream>
#include <string>

#include "trig/data/scene.h"

namespace trig::test {

struct PixelDifference {
  double mean = 0, max = 0;  // 8-bit levels
};

inline PixelDifference expect_model_view_matches_reference(const data::Scene& scene, size_t frame, size_t camera,
                                                            data::ResizeOptions options, const std::string& what) {
  PixelDifference out;
  const auto& cam = scene.info().cameras.at(camera);
  const auto ref = data::to_model_input(scene.image(frame, camera), scene.depth(frame, camera), cam.K, options);
  for (bool reduced : {true, false}) {
    options.reduced_decode = reduced;
    const auto fast = scene.model_view(frame, camera, options);
    EXPECT_EQ(fast.image.sizes(), ref.image.sizes()) << what;
    if (fast.image.sizes() != ref.image.sizes()) return out;
    const auto diff = (fast.image - ref.image).abs().mul(255.0);
    const double mean = diff.mean().item<double>(), max = diff.max().item<double>();
    std::cout << "[pixels] " << what << (reduced ? " (reduced decode)" : " (full decode)") << ": mean " << mean << ", max "
              << max << " 8-bit levels\n";
    if (reduced) {
      EXPECT_LT(mean, 1.0) << what;
      EXPECT_LT(max, 16.0) << what;
      out = {mean, max};
    } else {
      EXPECT_LT(max, 0.01) << what;
    }
    EXPECT_TRUE(fast.K.isApprox(ref.K, 1e-12)) << what << "\n" << fast.K << "\nvs\n" << ref.K;
    EXPECT_EQ(fast.depth.defined(), ref.depth.defined()) << what;
    if (fast.depth.defined() != ref.depth.defined()) return out;
    if (ref.depth.defined()) {
      const int64_t differ = fast.depth.ne(ref.depth).sum().item<int64_t>();
      EXPECT_EQ(differ, 0) << what << ": depth differs in " << differ << " pixels";
      EXPECT_GT(ref.depth.gt(0).sum().item<int64_t>(), 0) << what << ": no depth to compare";
    }
  }
  return out;
}

}  // namespace trig::test
