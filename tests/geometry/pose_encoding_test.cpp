#include <gtest/gtest.h>

#include <cmath>

#include "trig/geometry/pose_encoding.h"
#include "trig/geometry/transform.h"

namespace trig::geometry {

TEST(PoseEncoding, FixedValuesMatchVggtFormulas) {
  // cam_from_ref: 90° about z, t = (1, 2, 3); fx = 100, fy = 200 on a 294×518 (H×W) image.
  const auto r = at::tensor({0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0}, at::kDouble).view({3, 3});
  const auto extr = make_transform(r, at::tensor({1.0, 2.0, 3.0}, at::kDouble)).narrow(0, 0, 3);  // [3,4]
  const auto k = at::tensor({100.0, 0.0, 259.0, 0.0, 200.0, 147.0, 0.0, 0.0, 1.0}, at::kDouble).view({3, 3});
  const auto enc = pose_encoding_from_extrinsics(extr.view({1, 1, 3, 4}), k.view({1, 1, 3, 3}), 294, 518);
  ASSERT_EQ(enc.sizes(), (at::IntArrayRef{1, 1, 9}));
  const double s = std::sqrt(0.5);
  const auto expected = at::tensor({1.0, 2.0, 3.0, 0.0, 0.0, s, s,
                                    2 * std::atan(147.0 / 200.0),   // fov_h from f_y and H
                                    2 * std::atan(259.0 / 100.0)},  // fov_w from f_x and W
                                   at::kDouble);
  EXPECT_TRUE(at::allclose(enc.view({9}), expected, 0, 1e-12)) << enc;
  const auto dec = extrinsics_from_pose_encoding(enc, 294, 518);
  EXPECT_TRUE(at::allclose(dec.cam_from_ref.view({4, 4}).narrow(0, 0, 3), extr, 0, 1e-12));
  // Principal point at the exact centre (W/2, H/2), as VGGT decodes.
  EXPECT_TRUE(at::allclose(dec.intrinsics.view({3, 3}), k, 0, 1e-9));
}

TEST(PoseEncoding, RandomRoundTrip) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(5);
  const int64_t n = 40;
  auto q = at::randn({n, 4}, gen, at::kDouble);
  q = q / q.norm(2, -1, true);
  const auto pose = make_transform(rotation_from_quat_xyzw(q), 5 * at::randn({n, 3}, gen, at::kDouble));
  auto k = at::zeros({n, 3, 3}, at::kDouble);
  const auto f = 150 + 400 * at::rand({n, 2}, gen, at::kDouble);
  k.select(1, 0).select(1, 0).copy_(f.select(1, 0));
  k.select(1, 1).select(1, 1).copy_(f.select(1, 1));
  k.select(1, 0).select(1, 2).fill_(224 / 2.0);
  k.select(1, 1).select(1, 2).fill_(126 / 2.0);
  k.select(1, 2).select(1, 2).fill_(1);
  const auto enc = pose_encoding_from_extrinsics(pose, k, 126, 224);
  EXPECT_TRUE((enc.narrow(-1, 6, 1) >= 0).all().item<bool>());  // w >= 0
  const auto dec = extrinsics_from_pose_encoding(enc, 126, 224);
  EXPECT_LT((dec.cam_from_ref - pose).abs().max().item<double>(), 1e-9);
  EXPECT_LT((dec.intrinsics - k).abs().max().item<double>(), 1e-7);
  EXPECT_LT((pose_encoding_from_extrinsics(dec.cam_from_ref, dec.intrinsics, 126, 224) - enc).abs().max().item<double>(),
            1e-9);
}

TEST(PoseEncoding, BadShapesAreRejected) {
  EXPECT_THROW(extrinsics_from_pose_encoding(at::zeros({2, 8}), 10, 10), c10::Error);
  EXPECT_THROW(pose_encoding_from_extrinsics(at::eye(4).view({1, 4, 4}), at::eye(2).view({1, 2, 2}), 10, 10),
               c10::Error);
}

}  // namespace trig::geometry
