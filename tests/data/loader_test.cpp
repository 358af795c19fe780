#include <gtest/gtest.h>

#include <map>

#include <chrono>
#include <optional>
#include <thread>

#include "tests/support/shared_data.h"
#include "trig/core/config.h"
#include "trig/data/loader.h"
#include "trig/data/pipeline.h"
#include "trig/data/prepared.h"
#include "trig/data/sampler.h"
#include "trig/geometry/transform.h"

namespace trig::data {
namespace {

Clip marker_clip(int64_t k) {
  Clip c;
  c.images = at::full({1, 1, 3, 2, 2}, static_cast<float>(k));
  c.frame_indices = {k};
  return c;
}

// Sample k takes a pseudo-random time, so that workers finish out of order.
Clip slow_marker(int64_t k) {
  std::this_thread::sleep_for(std::chrono::microseconds(mix_seed(5, k) % 3000));
  return marker_clip(k);
}

std::vector<int64_t> drain(ClipLoader& loader) {
  std::vector<int64_t> out;
  while (auto c = loader.next()) out.push_back(c->frame_indices[0]);
  return out;
}

// A prepared scene of `frames` frames and 2 cameras at 64x36.
std::shared_ptr<PreparedScene> small_scene(const std::filesystem::path& dir, int frames, const std::string& name) {
  SceneInfo info;
  info.dataset = "unit";
  info.scene = name;
  for (int c = 0; c < 2; ++c) {
    CameraInfo cam;
    cam.name = c == 0 ? "CAM_FRONT" : "CAM_BACK";
    cam.width = 64;
    cam.height = 36;
    cam.K << 40, 0, 32, 0, 40, 18, 0, 0, 1;
    info.cameras.push_back(cam);
  }
  PreparedSceneWriter writer(dir, info, {"png"});
  for (int t = 0; t < frames; ++t) {
    Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();
    pose(0, 3) = t;
    writer.add_frame(t * 500000, pose, {at::full({3, 36, 64}, 0.1f * (t % 10)), at::zeros({3, 36, 64})},
                     {at::full({36, 64}, 10.0f + t), at::Tensor()});
  }
  writer.finish();
  return PreparedScene::open(dir);
}

}  // namespace

TEST(Loader, OrderDependsOnTheSeedNotOnTheWorkers) {
  std::vector<int64_t> expected(40);
  for (int64_t i = 0; i < 40; ++i) expected[i] = i;
  for (int64_t workers : {1, 4}) {
    ClipLoader loader(slow_marker, 40, {workers, 6, false});
    EXPECT_EQ(drain(loader), expected) << workers << " workers";
  }
  ClipLoader resumed(slow_marker, 40, {3, 2, false}, /*first=*/35);
  EXPECT_EQ(drain(resumed), (std::vector<int64_t>{35, 36, 37, 38, 39}));
}

TEST(Loader, ErrorsCarryTheSampleAndSkippingCountsThem) {
  auto failing = [](int64_t k) -> Clip {
    if (k == 3 || k == 7) throw Error("", "", "unit/scene-x/frame " + std::to_string(k) + "/CAM_FRONT: broken image");
    return marker_clip(k);
  };
  {
    ClipLoader loader(failing, 10, {2, 4, false});
    for (int i = 0; i < 3; ++i) ASSERT_TRUE(loader.next().has_value());
    try {
      loader.next();
      FAIL() << "the broken sample did not raise";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("unit/scene-x/frame 3/CAM_FRONT"), std::string::npos);
    }
  }
  ClipLoader skipping(failing, 10, {2, 4, true});
  EXPECT_EQ(drain(skipping), (std::vector<int64_t>{0, 1, 2, 4, 5, 6, 8, 9}));
  EXPECT_EQ(skipping.skipped(), 2);
}

TEST(Loader, StopsCleanlyWhileWorkersWait) {
  const auto t0 = std::chrono::steady_clock::now();
  {
    ClipLoader endless(marker_clip, -1, {4, 3, false});
    EXPECT_EQ(endless.next()->frame_indices[0], 0);
    EXPECT_EQ(endless.next()->frame_indices[0], 1);
  }  // destructor joins 4 workers blocked on a full prefetch window
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 5.0);
  EXPECT_THROW(ClipLoader(marker_clip, 1, {0, 1, false}), Error);
}

TEST(Sampler, EnumerationAndMixtureAreDeterministic) {
  test::ScratchDir dir;
  std::vector<ScenePtr> a = {small_scene(dir / "a1", 9, "a1"), small_scene(dir / "a2", 3, "a2")};
  std::vector<ScenePtr> b = {small_scene(dir / "b1", 5, "b1")};
  ClipOptions o;
  o.frames = 4;
  const auto clips = enumerate_clips(a, o);
  ASSERT_EQ(clips.size(), 2u);  // a1: starts 0 and 4 (non-overlapping); a2 is too short
  EXPECT_EQ(clips[1].frames, (std::vector<int64_t>{4, 5, 6, 7}));
  o.frame_stride = 2;
  EXPECT_EQ(enumerate_clips(a, o)[0].frames, (std::vector<int64_t>{0, 2, 4, 6}));
  o.frame_stride = 1;
  o.cameras = {"CAM_BACK"};
  EXPECT_EQ(enumerate_clips(a, o)[0].cameras, (std::vector<int64_t>{1}));
  o.cameras = {"CAM_SIDE"};
  EXPECT_THROW(enumerate_clips(a, o), Error);
  o.cameras = {};

  const MixtureSampler s1({a, b}, {3.0, 1.0}, o, 42), s2({a, b}, {3.0, 1.0}, o, 42), s3({a, b}, {3.0, 1.0}, o, 43);
  int same_seed = 0, other_seed = 0, from_a = 0;
  for (int64_t k = 0; k < 4000; ++k) {
    const auto r1 = s1.sample(k), r2 = s2.sample(k), r3 = s3.sample(k);
    same_seed += r1.dataset == r2.dataset && r1.scene == r2.scene && r1.frames == r2.frames;
    other_seed += r1.dataset == r3.dataset && r1.frames == r3.frames;
    from_a += r1.dataset == 0;
    ASSERT_LE(r1.frames.back(), static_cast<int64_t>((r1.dataset == 0 ? a : b)[r1.scene]->info().frames.size()) - 1);
  }
  EXPECT_EQ(same_seed, 4000);
  EXPECT_LT(other_seed, 4000);
  EXPECT_NEAR(from_a / 4000.0, 0.75, 0.03);  // weights 3:1
}

// frame_strides: each training clip's stride drawn uniformly from the list (0: the same frame
// repeated, a stationary ego), a stride too long for a scene giving way to the next; one stride draws
// exactly the samples of frame_stride; a negative stride names the field.
TEST(Sampler, FrameStridesAreDrawnUniformlyAndZeroRepeatsTheFrame) {
  test::ScratchDir dir;
  std::vector<ScenePtr> a = {small_scene(dir / "a1", 9, "a1"), small_scene(dir / "a2", 3, "a2")};
  ClipOptions o;
  o.frames = 2;
  o.frame_strides = {0, 1, 3};
  const MixtureSampler s(std::vector<std::vector<ScenePtr>>{a}, {1.0}, o, 7);
  std::map<int64_t, int> by_stride;
  std::map<int64_t, int> short_scene;
  for (int64_t k = 0; k < 6000; ++k) {
    const auto r = s.sample(k);
    ASSERT_EQ(r.frames.size(), 2u);
    const int64_t stride = r.frames[1] - r.frames[0];
    ++by_stride[stride];
    if (r.scene == 1) ++short_scene[stride];
    ASSERT_LE(r.frames.back(), static_cast<int64_t>(a[r.scene]->info().frames.size()) - 1);
  }
  EXPECT_EQ(by_stride.size(), 3u);
  for (const int64_t stride : {0, 1, 3}) EXPECT_NEAR(by_stride[stride] / 6000.0, 1.0 / 3, 0.03) << stride;
  EXPECT_EQ(short_scene.count(3), 0u);  // 3 frames hold no clip of stride 3
  EXPECT_GT(short_scene[0], 0);
  // One stride in the list draws what frame_stride alone draws.
  ClipOptions one = o, plain = o;
  one.frame_strides = {2};
  plain.frame_strides = {};
  plain.frame_stride = 2;
  const MixtureSampler s1(std::vector<std::vector<ScenePtr>>{a}, {1.0}, one, 7), s2(std::vector<std::vector<ScenePtr>>{a}, {1.0}, plain, 7);
  for (int64_t k = 0; k < 200; ++k) EXPECT_EQ(s1.sample(k).frames, s2.sample(k).frames) << k;
  o.frame_strides = {1, -1};
  test::expect_error([&] { MixtureSampler(std::vector<std::vector<ScenePtr>>{a}, {1.0}, o, 7); }, "", "frame_strides");
}

TEST(Sampler, LoadClipResizesEveryViewAndKeepsPoses) {
  test::ScratchDir dir;
  const auto scene = small_scene(dir / "s", 6, "s");
  ClipOptions o;
  o.frames = 3;
  const auto ref = enumerate_clips({scene}, o)[1];  // frames 3, 4, 5
  ResizeOptions r;
  r.width = 112;
  r.height = 56;
  const auto clip = load_clip(*scene, ref, r);
  EXPECT_EQ(clip.images.sizes(), (at::IntArrayRef{3, 2, 3, 56, 112}));
  EXPECT_EQ(clip.depth.sizes(), (at::IntArrayRef{3, 2, 56, 112}));
  EXPECT_NEAR(clip.images[1][0][0][20][20].item<float>(), 0.4f, 1e-2);   // frame 4, CAM_FRONT
  EXPECT_NEAR(clip.depth[2][0][10][10].item<float>(), 15.0f, 1e-2);      // frame 5 depth 15 m
  EXPECT_EQ(clip.depth[2][1].abs().sum().item<float>(), 0.f);            // CAM_BACK has no depth
  EXPECT_NEAR(clip.world_from_ego[0][0][3].item<double>(), 3.0, 1e-12);
  EXPECT_NEAR(clip.intrinsics[0][0][0][0].item<double>(), 40 * 112.0 / 64, 1e-9);
  EXPECT_EQ(clip.camera_names, (std::vector<std::string>{"CAM_FRONT", "CAM_BACK"}));
  EXPECT_EQ(clip.timestamps_us, (std::vector<int64_t>{1500000, 2000000, 2500000}));
  const auto batch = collate({clip, clip});
  EXPECT_EQ(batch.images.sizes(), (at::IntArrayRef{2, 3, 2, 3, 56, 112}));
  EXPECT_EQ(batch.cam_from_ref.sizes(), (at::IntArrayRef{2, 3, 2, 4, 4}));
  // The rig check: this unit scene's two cameras share one centre (as invalid poses replaced by the
  // identity would), which is refused naming the scene; 1.5 m apart, the clip passes.
  test::expect_error([&] { check_rig(clip); }, "unit/s", "degenerate rig");
  auto rig = clip;
  rig.ego_from_cam = clip.ego_from_cam.clone();
  rig.ego_from_cam[1][0][3] += 1.5;
  rig.world_from_cam = at::Tensor();  // the views' poses composed from the edited rig (data::world_from_cam)
  EXPECT_NO_THROW(check_rig(rig));
  // A broken file names the view it belongs to.
  std::filesystem::remove(dir / "s" / "images/CAM_BACK/000004.png");
  test::expect_error([&] { load_clip(*scene, ref, r); }, "000004.png", "unit/s/frame 4/CAM_BACK");
}

// data.progressive: the step of sample k is k / samples_per_step, and each stage holds while
// step < until × steps; the sizes reach the clips, also on a resumed or sharded stream.
TEST(Pipeline, ProgressiveResizingFollowsTheStepSchedule) {
  test::ScratchDir dir;
  small_scene(dir / "set" / "s1", 8, "s1");
  const std::string yaml = "data:\n  datasets:\n    - {type: prepared, root: " + (dir / "set").string() +
                           "}\n  clip: {frames: 2}\n  resize: {width: 56, height: 28}\n"
                           "  progressive: [{until: 0.25, width: 28, height: 14}, {until: 0.5, width: 42, height: 28}]\n";
  auto options = read_options<DataOptions>(Config::from_string(yaml, "data.yaml"), "data");
  const auto size = [&](int64_t step, int64_t steps) {
    const auto r = resize_at_step(options, step, steps);
    return std::to_string(r.width) + "x" + std::to_string(r.height);
  };
  // 8 steps: 0-1 (< 2), 2-3 (< 4), then data.resize; 10 steps: 0-2 (< 2.5), 3-4 (< 5), 5-9.
  const std::vector<std::string> eight{"28x14", "28x14", "42x28", "42x28", "56x28", "56x28", "56x28", "56x28"};
  for (int64_t s = 0; s < 8; ++s) EXPECT_EQ(size(s, 8), eight[s]) << "step " << s;
  const std::vector<std::string> ten{"28x14", "28x14", "28x14", "42x28", "42x28", "56x28", "56x28", "56x28", "56x28", "56x28"};
  for (int64_t s = 0; s < 10; ++s) EXPECT_EQ(size(s, 10), ten[s]) << "step " << s;
  EXPECT_EQ(resize_at_step(options, 0, 8).patch_size, options.resize.patch_size);  // the rest of data.resize kept

  const auto width_of = [](const std::optional<Clip>& clip) { return clip->images.size(-1); };
  // 2 clips a step over 4 steps: samples 0-1 are step 0 (28), 2-3 step 1 (42), 4-7 steps 2-3 (56).
  {
    auto loader = make_training_loader(options, 0, 0, 1, false, /*samples_per_step=*/2, /*steps=*/4);
    const std::vector<int64_t> widths{28, 28, 42, 42, 56, 56, 56, 56};
    for (int64_t k = 0; k < 8; ++k) {
      const auto clip = loader->next();
      EXPECT_EQ(width_of(clip), widths[k]) << "sample " << k;
      if (k == 0) {
        EXPECT_EQ(clip->images.size(-2), 14);
      }
    }
  }
  auto resumed = make_training_loader(options, /*first=*/3, 0, 1, false, 2, 4);
  EXPECT_EQ(width_of(resumed->next()), 42);
  EXPECT_EQ(width_of(resumed->next()), 56);
  auto rank1 = make_training_loader(options, 0, /*rank=*/1, /*world_size=*/2, false, 2, 4);  // samples 1, 3, 5
  for (int64_t w : {28, 42, 56}) EXPECT_EQ(width_of(rank1->next()), w);

  test::expect_error([&] { make_training_loader(options); }, "data.progressive", "needs the run's step count");
  test::expect_error([&] { make_evaluation_loader(options); }, "progressive", "for training");
  auto bad = options;
  bad.progressive[1].until = 0.2;
  test::expect_error([&] { check_progressive(bad); }, "data.progressive[1]", "increasing");
  bad = options;
  bad.progressive[0].width = 30;
  test::expect_error([&] { check_progressive(bad); }, "data.progressive[0]", "multiple of 14");
  bad = options;
  bad.progressive[1].until = 1.5;
  test::expect_error([&] { check_progressive(bad); }, "data.progressive[1]", "(0.25, 1]");
  test::expect_error(
      [&] { read_options<DataOptions>(Config::from_string("data: {progressive: [{until: half}]}", "p.yaml"), "data"); },
      "p.yaml", "progressive");
}

TEST(Pipeline, ConfigDrivenLoadersAreReproducible) {
  test::ScratchDir dir;
  small_scene(dir / "set" / "s1", 8, "s1");
  small_scene(dir / "set" / "s2", 6, "s2");
  const std::string yaml = "data:\n  seed: 3\n  datasets:\n    - {type: prepared, root: " + (dir / "set").string() +
                           ", weight: 2}\n  clip: {frames: 2}\n  resize: {width: 56, height: 28}\n"
                           "  jitter: {probability: 1.0}\n  loader: {workers: 3, prefetch: 2}\n";
  const auto cfg = Config::from_string(yaml, "data.yaml");
  auto options = read_options<DataOptions>(cfg, "data");
  EXPECT_EQ(options.datasets.at(0).weight, 2.0);
  std::vector<at::Tensor> first;
  {
    auto loader = make_training_loader(options);
    for (int i = 0; i < 6; ++i) first.push_back(loader->next()->images);
  }
  options.loader.workers = 1;
  auto again = make_training_loader(options);
  for (int i = 0; i < 6; ++i) EXPECT_TRUE(at::equal(again->next()->images, first[i])) << "sample " << i;
  auto resumed = make_training_loader(options, /*first=*/4);
  EXPECT_TRUE(at::equal(resumed->next()->images, first[4]));
  // Evaluation: every non-overlapping 2-frame clip once (4 + 3).
  auto eval = make_evaluation_loader(options);
  int n = 0;
  while (eval->next()) ++n;
  EXPECT_EQ(n, 7);
  // A bad entry names where it is.
  options.datasets[0].root = (dir / "nothing").string();
  test::expect_error([&] { open_datasets(options); }, "nothing", "data.datasets[0] (prepared)");
  test::expect_error([&] { read_options<DataOptions>(Config::from_string("data: {clip: {frame: 2}}", "d.yaml"), "data"); },
                     "d.yaml", "did you mean 'data.clip.frames'");
}

}  // namespace trig::data
