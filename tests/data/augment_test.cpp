#include <gtest/gtest.h>

#include <set>

#include "tests/support/shared_data.h"
#include "trig/core/config.h"
#include "trig/data/augment.h"
#include "trig/data/pipeline.h"
#include "trig/data/prepared.h"
#include "trig/data/sampler.h"
#include "trig/data/synth.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/transform.h"

namespace trig::data {
namespace {

// A 3-frame, 6-camera trig_synth clip at 126×70 (its K scaled by the resize, as training sees it).
class Augment : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = std::make_unique<test::ScratchDir>();
    SynthOptions o;
    o.scenes = 1;
    o.frames = 3;
    o.width = 128;
    o.height = 72;
    o.seed = 11;
    const auto paths = write_synthetic_scenes(dir_->path(), o, 2);
    const auto scene = PreparedScene::open(paths.at(0));
    ClipRef ref;
    ref.frames = {0, 1, 2};
    for (int64_t c = 0; c < 6; ++c) ref.cameras.push_back(c);
    ResizeOptions resize;
    resize.width = 126;
    resize.height = 70;
    clip_ = std::make_unique<Clip>(load_clip(*scene, ref, resize));
  }
  static void TearDownTestSuite() {
    clip_.reset();
    dir_.reset();
  }
  static std::unique_ptr<test::ScratchDir> dir_;
  static std::unique_ptr<Clip> clip_;
};
std::unique_ptr<test::ScratchDir> Augment::dir_;
std::unique_ptr<Clip> Augment::clip_;

// Every valid pixel of view (ts, cs), back-projected with its depth and K and moved by the clip's
// poses into view (tt, ct): [N, 3] = (u, v, z) there, with the source pixel indices.
struct Projected {
  at::Tensor target;  // [N,3] u, v, z in the target view
  at::Tensor source;  // [N] flat source pixel index (row-major)
};
Projected project(const Clip& clip, int64_t ts, int64_t cs, int64_t tt, int64_t ct) {
  const auto refs = cam_from_ref(clip);  // [T,C,4,4] float64
  const auto depth = clip.depth[ts][cs].to(at::kDouble);
  const auto pts = geometry::points_in_cam_from_depth(depth, clip.intrinsics[ts][cs].to(at::kDouble)).reshape({-1, 3});
  const auto tgt_from_src = at::matmul(refs[tt][ct], geometry::invert_rigid(refs[ts][cs]));
  const auto in_t = geometry::transform_points(tgt_from_src, pts);
  const auto uv = geometry::project_points(clip.intrinsics[tt][ct].to(at::kDouble), in_t);
  const auto valid = (depth.reshape({-1}) > 0).nonzero().squeeze(1);
  return {at::cat({uv, in_t.narrow(1, 2, 1)}, 1).index_select(0, valid), valid};
}

// b's projections reordered to a's pixels: for each original pixel (v, u) of `a`, the row of `b` whose
// source pixel is its mirror (v, W−1−u) in the flipped view (every mirror must be there).
at::Tensor at_mirrored_pixels(const Projected& a, const Projected& b, int64_t w) {
  const auto v = a.source.div(w, "floor"), u = a.source.remainder(w);
  const auto mirrored_index = v * w + (w - 1 - u);
  const auto order = at::argsort(b.source);
  const auto pos = at::searchsorted(b.source.index_select(0, order), mirrored_index);
  EXPECT_TRUE(at::equal(b.source.index_select(0, order.index_select(0, pos)), mirrored_index));
  return b.target.index_select(0, order.index_select(0, pos));
}

// The mirrored clip is the picture of a mirrored world: a point seen at (u, v) with depth z in view
// (t, c) is, after the flip, seen at (W−1−u, v) with depth z, and the mirrored poses carry it to the
// mirror image of where the original poses carry it, in every other view and frame.
TEST_F(Augment, FlipWithTheRigMirroredKeepsDepthPosesAndIntrinsicsConsistent) {
  const auto& clip = *clip_;
  const auto flipped = mirror_clip(clip);
  const int64_t w = clip.images.size(-1);
  ASSERT_EQ(flipped.images.sizes(), clip.images.sizes());
  EXPECT_TRUE(at::equal(flipped.depth, clip.depth.flip({-1})));
  // Poses stay rigid (rotation determinant +1).
  const auto refs = cam_from_ref(flipped);
  EXPECT_LT((at::linalg_det(refs.narrow(-1, 0, 3).narrow(-2, 0, 3)) - 1).abs().max().item<double>(), 1e-9);
  EXPECT_LT((at::linalg_det(flipped.ego_from_cam.narrow(-1, 0, 3).narrow(-2, 0, 3)) - 1).abs().max().item<double>(), 1e-9);
  // Reference-frame relation: cam_from_ref' = F·cam_from_ref·F.
  const auto f = at::diag(at::tensor({-1.0, 1.0, 1.0, 1.0}, at::kDouble));
  EXPECT_LT((refs - f.matmul(cam_from_ref(clip)).matmul(f)).abs().max().item<double>(), 1e-9);
  int64_t checked = 0;
  for (const auto& [ts, cs, tt, ct] : std::vector<std::array<int64_t, 4>>{{0, 0, 1, 0}, {0, 0, 0, 1}, {1, 2, 2, 0}, {2, 4, 0, 3}, {1, 5, 1, 0}}) {
    SCOPED_TRACE(testing::Message() << "(t" << ts << ",c" << cs << ") -> (t" << tt << ",c" << ct << ")");
    const auto a = project(clip, ts, cs, tt, ct);
    const auto b = project(flipped, ts, cs, tt, ct);
    ASSERT_EQ(a.source.size(0), b.source.size(0));
    // Match each original pixel (v, u) with its mirror (v, W−1−u) in the flipped source view.
    const auto bt = at_mirrored_pixels(a, b, w);
    const auto expect_u = static_cast<double>(w - 1) - a.target.select(1, 0);
    // Exact up to the float32 rounding of the stored poses (points up to 150 m away): 1e-3 pixel, 1e-5 of z.
    EXPECT_LT((bt.select(1, 0) - expect_u).abs().max().item<double>(), 1e-3);
    EXPECT_LT((bt.select(1, 1) - a.target.select(1, 1)).abs().max().item<double>(), 1e-3);
    EXPECT_LT(((bt.select(1, 2) - a.target.select(1, 2)).abs() / a.target.select(1, 2).abs()).max().item<double>(), 1e-5);
    checked += a.source.size(0);
  }
  EXPECT_GT(checked, 5 * 126 * 70 / 2);
  // The check can fail: flipping the pictures without mirroring the rig breaks it.
  Clip images_only = flipped;
  images_only.ego_from_cam = clip.ego_from_cam;
  images_only.world_from_ego = clip.world_from_ego;
  images_only.world_from_cam = clip.world_from_cam;
  const auto a = project(clip, 0, 0, 0, 1), b = project(images_only, 0, 0, 0, 1);
  ASSERT_GT(b.source.size(0), 0);
  EXPECT_GT((b.target.select(1, 2).mean() - a.target.select(1, 2).mean()).abs().item<double>() +
                (b.target.select(1, 0).mean() - (w - 1 - a.target.select(1, 0)).mean()).abs().item<double>(),
            1.0);
  // Twice is the identity.
  const auto twice = mirror_clip(flipped);
  EXPECT_TRUE(at::allclose(twice.ego_from_cam, clip.ego_from_cam, 0, 1e-12));
  EXPECT_TRUE(at::allclose(twice.world_from_ego, clip.world_from_ego, 0, 1e-9));
  ASSERT_TRUE(clip.world_from_cam.defined());
  EXPECT_TRUE(at::allclose(twice.world_from_cam, clip.world_from_cam, 0, 1e-9));
  // Each view's own pose (the loader always carries it) mirrors like the composed one.
  Clip composed = flipped;
  composed.world_from_cam = at::Tensor();
  EXPECT_LT((world_from_cam(composed) - flipped.world_from_cam).abs().max().item<double>(), 1e-9);
  EXPECT_TRUE(at::allclose(twice.intrinsics, clip.intrinsics, 0, 1e-12));
  EXPECT_TRUE(at::equal(twice.images, clip.images));
}

// A skewed K (rig folders accept K[0][1] != 0): the mirror image of pixel (u, v) is (W−1−u, v) only if
// the flip negates the skew with cx. Back-projected through the skewed K and projected into another
// view, the flipped clip must land at the mirrored pixels, as without skew.
TEST_F(Augment, FlipNegatesTheSkewOfK) {
  Clip skewed = *clip_;
  skewed.intrinsics = clip_->intrinsics.clone();
  skewed.intrinsics.select(-2, 0).select(-1, 1).fill_(7.5);
  const auto flipped = mirror_clip(skewed);
  EXPECT_LT((flipped.intrinsics.select(-2, 0).select(-1, 1) + 7.5).abs().max().item<double>(), 1e-12);
  const int64_t w = skewed.images.size(-1);
  const auto a = project(skewed, 0, 0, 1, 0), b = project(flipped, 0, 0, 1, 0);
  ASSERT_EQ(a.source.size(0), b.source.size(0));
  const auto bt = at_mirrored_pixels(a, b, w);
  EXPECT_LT((bt.select(1, 0) - (static_cast<double>(w - 1) - a.target.select(1, 0))).abs().max().item<double>(), 1e-3);
  EXPECT_LT((bt.select(1, 1) - a.target.select(1, 1)).abs().max().item<double>(), 1e-3);
}

// A random camera subset keeps camera 0 (the reference) and the others' order, and is a plain
// selection: its depth, K and cam_from_ref are the selected ones of the full clip.
TEST_F(Augment, CameraSubsetsKeepTheReferenceAndSelectExactly) {
  const auto& clip = *clip_;
  AugmentOptions o;
  o.cameras = 3;
  std::set<std::vector<std::string>> seen;
  for (uint64_t seed = 0; seed < 24; ++seed) {
    const auto out = augment_clip(clip, o, at::make_generator<at::CPUGeneratorImpl>(seed));
    ASSERT_EQ(out.cameras(), 3);
    ASSERT_EQ(out.camera_names.size(), 3u);
    EXPECT_EQ(out.camera_names[0], clip.camera_names[0]);
    std::vector<int64_t> index;
    for (const auto& n : out.camera_names)
      index.push_back(std::find(clip.camera_names.begin(), clip.camera_names.end(), n) - clip.camera_names.begin());
    EXPECT_TRUE(std::is_sorted(index.begin(), index.end()));
    const auto sel = at::tensor(index, at::kLong);
    EXPECT_TRUE(at::equal(out.depth, clip.depth.index_select(1, sel)));
    EXPECT_TRUE(at::equal(out.intrinsics, clip.intrinsics.index_select(1, sel)));
    EXPECT_LT((cam_from_ref(out) - cam_from_ref(clip).index_select(1, sel)).abs().max().item<double>(), 1e-12);
    seen.insert(out.camera_names);
    // The same draw gives the same subset.
    EXPECT_EQ(augment_clip(clip, o, at::make_generator<at::CPUGeneratorImpl>(seed)).camera_names, out.camera_names);
  }
  EXPECT_GE(seen.size(), 5u) << "24 draws of 2 cameras out of 5 should give several subsets";
  // flip_probability 1 flips every clip; 0 none.
  o = AugmentOptions{};
  o.flip_probability = 1;
  EXPECT_TRUE(at::equal(augment_clip(clip, o, at::make_generator<at::CPUGeneratorImpl>(1)).images, clip.images.flip({-1})));
  o.flip_probability = 0;
  o.cameras = 0;
  EXPECT_TRUE(at::equal(augment_clip(clip, o, at::make_generator<at::CPUGeneratorImpl>(1)).images, clip.images));
}

TEST(AugmentOptions, OutOfRangeValuesNameTheKey) {
  const auto bad = [](const std::string& yaml, const std::string& key) {
    test::expect_error([&] {
      read_options<DataOptions>(Config::from_string(yaml, "aug.yaml"), "data").augment.check();
    }, "", key);
  };
  bad("data: {augment: {flip_probability: 1.5}}\n", "flip_probability");
  bad("data: {augment: {cameras: 1}}\n", "cameras");
  test::expect_error([] { (void)read_options<DataOptions>(Config::from_string("data: {augment: {flip: 0.5}}\n", "aug.yaml"), "data"); },
                     "aug.yaml", "flip");
  test::expect_error([] { (void)read_options<DataOptions>(Config::from_string("data: {augment: {cameras: two}}\n", "aug.yaml"), "data"); },
                     "aug.yaml", "cameras");
}

}  // namespace
}  // namespace trig::data
