// The benchmark protocol on synthetic clips: ground truth scores perfectly, known perturbations give
// hand-computed values, NaN clips are reported and excluded, bad prediction files are errors.

#include <gtest/gtest.h>

#include <algorithm>

#include <ATen/ATen.h>

#include <cmath>
#include <fstream>
#include <limits>

#include "tests/support/shared_data.h"
#include "trig/core/config.h"
#include "trig/data/prepared.h"
#include "trig/data/synth.h"
#include "trig/eval/protocol.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/transform.h"
#include "trig/io/safetensors.h"

namespace trig::eval {
namespace {

constexpr double kPi = 3.14159265358979323846;

at::Tensor yaw(double deg) {  // rotation about z (FLU up)
  return geometry::rotation_from_axis_angle(at::tensor({0.0, 0.0, 1.0}, at::kDouble),
                                            at::tensor(deg * kPi / 180.0, at::kDouble))
      .reshape({3, 3});
}

// T=3 frames driving 5 m forward per frame, C=2 cameras at the ego origin (front, left), 10×8 pixels,
// depth in [2, 20) m (all valid), so that ego ray depth = camera ray depth.
data::Clip synthetic_clip() {
  const int64_t T = 3, C = 2, H = 8, W = 10;
  data::Clip clip;
  clip.dataset = "synthetic";
  clip.scene = "scene-a";
  clip.frame_indices = {0, 1, 2};
  clip.camera_names = {"CAM_FRONT", "CAM_LEFT"};
  const auto flu_from_rdf = geometry::flu_from_rdf();
  clip.ego_from_cam = at::stack({flu_from_rdf, at::matmul(geometry::make_transform(yaw(90), at::zeros({3}, at::kDouble)),
                                                          flu_from_rdf)});
  std::vector<at::Tensor> world;
  for (int64_t t = 0; t < T; ++t)
    world.push_back(geometry::make_transform(yaw(0), at::tensor({5.0 * t, 0.0, 0.0}, at::kDouble)));
  clip.world_from_ego = at::stack(world);
  auto k = at::tensor({8.0, 0.0, 5.0, 0.0, 8.0, 4.0, 0.0, 0.0, 1.0}, at::kDouble).view({1, 1, 3, 3});
  clip.intrinsics = k.expand({T, C, 3, 3}).clone();
  const auto grid = at::arange(H * W, at::kFloat).view({H, W});
  clip.depth = (2.0 + (grid.unsqueeze(0).unsqueeze(0) + 7.0 * at::arange(T * C, at::kFloat).view({T, C, 1, 1})).remainder(18.0))
                   .contiguous();
  clip.images = at::zeros({T, C, 3, H, W});
  return clip;
}

ClipPrediction ground_truth_prediction(const data::Clip& clip) {
  ClipPrediction p;
  p.frame_index = at::tensor(clip.frame_indices, at::kLong);
  p.depth = clip.depth.clone();
  p.cam_from_ref = data::cam_from_ref(clip);
  // Flattened views: points_in_ref_from_depth only broadcasts one leading dimension.
  const int64_t T = clip.depth.size(0), C = clip.depth.size(1), H = clip.depth.size(2), W = clip.depth.size(3);
  p.points = geometry::points_in_ref_from_depth(clip.depth.to(at::kDouble).reshape({T * C, H, W}),
                                                clip.intrinsics.reshape({T * C, 3, 3}),
                                                geometry::invert_rigid(p.cam_from_ref).reshape({T * C, 4, 4}))
                 .reshape({T, C, H, W, 3})
                 .to(at::kFloat);
  return p;
}

EvalOptions small_options() {
  EvalOptions o;
  o.threads = 2;
  return o;
}

TEST(Protocol, GroundTruthScoresPerfectly) {
  const auto clip = synthetic_clip();
  const auto r = evaluate_clip(clip, ground_truth_prediction(clip), small_options());
  EXPECT_TRUE(r.invalid.empty());
  EXPECT_EQ(r.valid_pixels, 3 * 2 * 80);
  EXPECT_NEAR(r.metrics.at("acc"), 0.0, 1e-5);
  EXPECT_NEAR(r.metrics.at("comp"), 0.0, 1e-5);
  EXPECT_NEAR(r.metrics.at("abs_rel"), 0.0, 1e-6);
  EXPECT_DOUBLE_EQ(r.metrics.at("delta_1.25"), 1.0);
  for (const char* m : {"auc@5", "auc@10", "auc@15", "auc@30", "rra@30", "rta@30"}) EXPECT_DOUBLE_EQ(r.metrics.at(m), 100.0) << m;
  EXPECT_EQ(r.pair_errors.size(), 3u);
  EXPECT_NEAR(r.metrics.at("ego_t_m"), 0.0, 1e-9);
  EXPECT_NEAR(r.metrics.at("ego_len_pct"), 0.0, 1e-9);
}

// The AUC cannot see the ego motion's length; ego_t_m / ego_len_pct do. With camera 0 at the ego
// origin, scaling every predicted translation by k scales each pair's relative translation by k: a
// prediction that stands still is off by the whole motion L (100 %), one at half speed by L/2 (50 %),
// and both keep AUC@30 at 100 (same directions; no motion counts as 90° only for the standing one).
TEST(Protocol, EgoTranslationErrorSeesTheLengthTheAucCannot) {
  const auto clip = synthetic_clip();
  auto p = ground_truth_prediction(clip);
  auto scaled = [&](double k) {
    auto q = p;
    q.cam_from_ref = p.cam_from_ref.clone();
    q.cam_from_ref.select(-1, 3).narrow(-1, 0, 3).mul_(k);
    return evaluate_clip(clip, q, small_options());
  };
  const auto still = scaled(0.0), half = scaled(0.5), doubled = scaled(2.0);
  const double motion = still.metrics.at("ego_t_m");
  EXPECT_GT(motion, 0.1);
  EXPECT_NEAR(still.metrics.at("ego_len_pct"), 100.0, 1e-9);
  EXPECT_NEAR(half.metrics.at("ego_t_m"), 0.5 * motion, 1e-9);
  EXPECT_NEAR(half.metrics.at("ego_len_pct"), 50.0, 1e-9);
  EXPECT_NEAR(doubled.metrics.at("ego_t_m"), motion, 1e-9);
  EXPECT_NEAR(doubled.metrics.at("ego_len_pct"), 100.0, 1e-9);
  EXPECT_DOUBLE_EQ(half.metrics.at("auc@30"), 100.0);
  EXPECT_FALSE(higher_is_better("ego_t_m"));
  EXPECT_FALSE(higher_is_better("prior_ego_len_pct"));
  EXPECT_TRUE(higher_is_better("prior_auc@30"));
}

TEST(Protocol, DepthScaledByElevenTenths) {
  const auto clip = synthetic_clip();
  auto p = ground_truth_prediction(clip);
  p.depth = p.depth * 1.1;
  const auto r = evaluate_clip(clip, p, small_options());
  // Cameras at the ego origin: ego ray depth scales by 1.1 → AbsRel 0.1, ratio 1.1 < 1.25 → δ = 1.
  EXPECT_NEAR(r.metrics.at("abs_rel"), 0.1, 1e-6);
  EXPECT_DOUBLE_EQ(r.metrics.at("delta_1.25"), 1.0);
  // The points are unchanged, so are Acc/Comp and the poses.
  EXPECT_NEAR(r.metrics.at("acc"), 0.0, 1e-5);
  EXPECT_DOUBLE_EQ(r.metrics.at("auc@30"), 100.0);
  // ×1.3 fails δ everywhere.
  p.depth = clip.depth * 1.3;
  EXPECT_DOUBLE_EQ(evaluate_clip(clip, p, small_options()).metrics.at("delta_1.25"), 0.0);
}

TEST(Protocol, OneFrameRotated) {
  // 2.5° (not 2°: an error of exactly 2° sits on a 1° bin edge, where rounding would pick the bin).
  const auto clip = synthetic_clip();
  auto p = ground_truth_prediction(clip);
  // Yaw the ego of frame 1 by 2.5° about its origin (camera 0 sits there): cam0_from_ref' =
  // cam0_from_ego · R · ego_from_cam0 · cam0_from_ref.
  const auto e0 = clip.ego_from_cam[0];
  const auto rot = at::matmul(at::matmul(geometry::invert_rigid(e0), geometry::make_transform(yaw(2.5), at::zeros({3}, at::kDouble))), e0);
  p.cam_from_ref[1][0] = at::matmul(rot, p.cam_from_ref[1][0]);
  const auto r = evaluate_clip(clip, p, small_options());
  // Pairs (0,1): rotation 2.5°, translation 0; (0,2): 0; (1,2): both 2.5° → max errors {2.5, 0, 2.5}.
  ASSERT_EQ(r.pair_errors.size(), 3u);
  EXPECT_NEAR(r.pair_errors[0], 2.5, 1e-6);
  EXPECT_NEAR(r.pair_errors[1], 0.0, 1e-5);
  EXPECT_NEAR(r.pair_errors[2], 2.5, 1e-6);
  // AUC@5: cumulative 1/3, 1/3, 1, 1, 1 → 11/15; AUC@10: (2/3 + 8)/10; AUC@30: (2/3 + 28)/30.
  EXPECT_NEAR(r.metrics.at("auc@5"), 100.0 * 11.0 / 15.0, 1e-9);
  EXPECT_NEAR(r.metrics.at("auc@10"), 100.0 * (2.0 / 3.0 + 8.0) / 10.0, 1e-9);
  EXPECT_NEAR(r.metrics.at("auc@30"), 100.0 * (2.0 / 3.0 + 28.0) / 30.0, 1e-9);
  EXPECT_DOUBLE_EQ(r.metrics.at("rra@30"), 100.0);
  EXPECT_NEAR(r.metrics.at("acc"), 0.0, 1e-5);
}

// The prior fed in is scored beside the model (prior_fed "full"): a ground-truth prior scores 100 (its
// error is 0), a prior with frame 1 yawed by 2.5° scores what a prediction with those poses scores, and
// the prior's columns exist only when a trajectory was fed in.
TEST(Protocol, ThePriorFedInIsScoredBesideTheModel) {
  const auto clip = synthetic_clip();
  const auto p = ground_truth_prediction(clip);
  auto o = small_options();
  const auto plain = metric_names(o);
  EXPECT_EQ(std::count(plain.begin(), plain.end(), "prior_auc@30"), 0);
  o.prior_fed = "full";
  const auto names = metric_names(o);
  EXPECT_EQ(std::count(names.begin(), names.end(), "prior_auc@30"), 1);
  auto r = evaluate_clip(clip, p, o, "clip", data::cam_from_ref(clip));
  for (const char* m : {"prior_auc@5", "prior_auc@30", "prior_rra@30", "prior_rta@30"}) EXPECT_DOUBLE_EQ(r.metrics.at(m), 100.0) << m;
  // A drifted prior: frame 1's ego yawed by 2.5°, the model exact.
  auto drifted = data::cam_from_ref(clip);
  const auto e0 = clip.ego_from_cam[0];
  const auto rot = at::matmul(at::matmul(geometry::invert_rigid(e0), geometry::make_transform(yaw(2.5), at::zeros({3}, at::kDouble))), e0);
  drifted[1][0] = at::matmul(rot, drifted[1][0]);
  r = evaluate_clip(clip, p, o, "clip", drifted);
  EXPECT_NEAR(r.metrics.at("prior_auc@30"), 100.0 * (2.0 / 3.0 + 28.0) / 30.0, 1e-9);
  EXPECT_DOUBLE_EQ(r.metrics.at("auc@30"), 100.0);
  // Scoring the prior needs it.
  test::expect_error([&] { evaluate_clip(clip, p, o, "clip.safetensors"); }, "clip.safetensors", "prior");
}

TEST(Protocol, Sim3AlignmentUndoesAScale) {
  const auto clip = synthetic_clip();
  auto p = ground_truth_prediction(clip);
  p.points = p.points * 0.5;
  p.depth = p.depth * 0.5;
  auto none = evaluate_clip(clip, p, small_options());
  EXPECT_GT(none.metrics.at("acc"), 0.5);
  EXPECT_NEAR(none.metrics.at("abs_rel"), 0.5, 1e-6);
  auto o = small_options();
  o.align = "sim3";
  const auto r = evaluate_clip(clip, p, o);
  EXPECT_NEAR(r.metrics.at("acc"), 0.0, 1e-4);
  EXPECT_NEAR(r.metrics.at("comp"), 0.0, 1e-4);
  EXPECT_NEAR(r.metrics.at("abs_rel"), 0.0, 1e-5);
}

TEST(Protocol, ValidMaskUsesDepthAndRayDepth) {
  auto clip = synthetic_clip();
  clip.depth[0][0][0][0] = 0.5;    // < 1 m
  clip.depth[0][0][0][1] = 150.0;  // ray depth > 100 m
  clip.depth[0][0][0][2] = 0.0;    // no GT
  auto p = ground_truth_prediction(clip);
  p.depth[0][0][0][0] = 1000.0;  // errors at invalid pixels do not count
  p.depth[0][0][0][1] = 1.0;
  const auto r = evaluate_clip(clip, p, small_options());
  EXPECT_EQ(r.valid_pixels, 3 * 2 * 80 - 3);
  EXPECT_NEAR(r.metrics.at("abs_rel"), 0.0, 1e-6);
}

TEST(Protocol, NonFiniteClipIsNaNAndExcludedFromItsScene) {
  const auto clip = synthetic_clip();
  auto p = ground_truth_prediction(clip);
  p.points[1][0][2][3][0] = std::numeric_limits<float>::quiet_NaN();
  const auto bad = evaluate_clip(clip, p, small_options());
  EXPECT_NE(bad.invalid.find("points"), std::string::npos);
  EXPECT_TRUE(std::isnan(bad.metrics.at("acc")));
  auto good = evaluate_clip(clip, ground_truth_prediction(clip), small_options());
  good.clip = 1;
  const auto b = aggregate("synthetic", {bad, good}, small_options());
  ASSERT_EQ(b.scenes.size(), 1u);
  ASSERT_EQ(b.nan_clips.size(), 1u);
  EXPECT_NE(b.nan_clips[0].find("scene-a/clip_0"), std::string::npos);
  EXPECT_NEAR(b.metrics.at("acc"), 0.0, 1e-5);
  EXPECT_DOUBLE_EQ(b.metrics.at("auc@30"), 100.0);
}

TEST(Protocol, AggregationWeightsClipsByLength) {
  auto make = [](const std::string& scene, int64_t frames, double acc) {
    ClipResult c;
    c.scene = scene;
    c.frames = frames;
    for (const auto& n : metric_names(EvalOptions{})) c.metrics[n] = acc;
    return c;
  };
  // Scene a: (3·1 + 1·3)/4 = 1.5; scene b: 2.5 (a NaN clip excluded); dataset: (1.5 + 2.5)/2 = 2.
  const auto b = aggregate("x", {make("a", 3, 1.0), make("a", 1, 3.0), make("b", 2, 2.5),
                                 make("b", 5, std::numeric_limits<double>::quiet_NaN())},
                           EvalOptions{});
  ASSERT_EQ(b.scenes.size(), 2u);
  EXPECT_DOUBLE_EQ(b.scenes[0].metrics.at("acc"), 1.5);
  EXPECT_DOUBLE_EQ(b.scenes[1].metrics.at("acc"), 2.5);
  EXPECT_DOUBLE_EQ(b.metrics.at("acc"), 2.0);
  EXPECT_EQ(b.nan_clips.size(), 1u);
}

TEST(Protocol, OptionsAreChecked) {
  EvalOptions o;
  o.align = "sim4";
  EXPECT_THROW(o.check(), trig::Error);
  o = EvalOptions{};
  o.auc_thresholds = {};
  EXPECT_THROW(o.check(), trig::Error);
  const auto config = trig::Config::from_string("eval: {benchmark: k, clip_frames: 8, align: sim3}");
  const auto read = trig::read_options<EvalOptions>(config, "eval");
  EXPECT_EQ(read.clip_frames, 8);
  EXPECT_EQ(read.align, "sim3");
  EXPECT_THROW(trig::read_options<EvalOptions>(trig::Config::from_string("eval: {clip_frame: 8}"), "eval"), trig::Error);
}

TEST(PredictionFile, RoundTripAndBadInputs) {
  test::ScratchDir dir;
  const auto clip = synthetic_clip();
  const auto p = ground_truth_prediction(clip);
  const auto good = dir / "scene-a/clip_0.safetensors";
  infer::write_prediction(good, p);
  const auto back = infer::read_prediction(good);
  EXPECT_TRUE(at::allclose(back.points, p.points));
  EXPECT_EQ(back.frame_index.size(0), 3);

  const auto missing = dir / "missing.safetensors";
  io::save_safetensors(missing, {{"frame_index", p.frame_index}, {"depth", p.depth}, {"cam_from_ref", p.cam_from_ref}});
  test::expect_error([&] { infer::read_prediction(missing); }, missing.string(), "points");

  const auto wrong = dir / "wrong.safetensors";
  io::save_safetensors(wrong, {{"frame_index", p.frame_index}, {"depth", p.depth}, {"points", p.points.select(4, 0)},
                               {"cam_from_ref", p.cam_from_ref}});
  test::expect_error([&] { infer::read_prediction(wrong); }, wrong.string(), "points");

  const auto junk = dir / "junk.safetensors";
  test::write_bytes(junk, "this is not a safetensors file at all");
  EXPECT_THROW(infer::read_prediction(junk), trig::Error);
  try {
    infer::read_prediction(junk);
  } catch (const trig::Error& e) {
    EXPECT_NE(std::string(e.what()).find("junk.safetensors"), std::string::npos) << e.what();
  }

  // A prediction whose size disagrees with the ground truth is an error naming the source.
  auto small = p;
  small.depth = p.depth.slice(3, 0, 5);
  test::expect_error([&] { evaluate_clip(clip, small, small_options(), "pred.safetensors"); }, "pred.safetensors", "depth");
}

TEST(Benchmark, PreparedScenesSplitAndClips) {
  test::ScratchDir dir;
  data::SynthOptions so;
  so.scenes = 2;
  so.frames = 5;
  so.cameras = 2;
  so.width = 28;
  so.height = 14;
  so.shadows = false;
  const auto scenes_dirs = data::write_synthetic_scenes(dir / "data", so, 2);
  ASSERT_EQ(scenes_dirs.size(), 2u);
  const std::string second = data::synth_scene_name(so, 1);
  {
    std::ofstream split((dir / "val.txt").string());
    split << "# benchmark scenes\n" << second << "\n";
  }
  EvalOptions o = small_options();
  o.split = (dir / "val.txt").string();
  o.clip_frames = 2;
  o.resize.width = 28;
  o.resize.height = 14;
  const auto scenes = open_benchmark_scenes(o, dir / "data");
  ASSERT_EQ(scenes.size(), 1u);
  EXPECT_EQ(scenes[0]->info().scene, second);
  // 5 frames in clips of 2: [0,1], [2,3], [4].
  const auto clips = evaluation_clips(*scenes[0], o);
  ASSERT_EQ(clips.size(), 3u);
  EXPECT_EQ(clips[2].frames, std::vector<int64_t>{4});
  EXPECT_EQ(clips[0].cameras.size(), 2u);
  // Ground truth on rendered scenes (sky = no depth) scores perfectly; the 1-frame clip is NaN for pose.
  std::vector<ClipResult> results;
  for (size_t k = 0; k < clips.size(); ++k) {
    const auto clip = data::load_clip(*scenes[0], clips[k], o.resize);
    auto r = evaluate_clip(clip, ground_truth_prediction(clip), o);
    r.clip = static_cast<int64_t>(k);
    results.push_back(r);
  }
  const auto b = aggregate("synthetic", results, o);
  EXPECT_NEAR(b.metrics.at("acc"), 0.0, 1e-4);
  EXPECT_NEAR(b.metrics.at("abs_rel"), 0.0, 1e-5);
  EXPECT_DOUBLE_EQ(b.metrics.at("auc@30"), 100.0);
  ASSERT_EQ(b.nan_clips.size(), 1u);
  EXPECT_NE(b.nan_clips[0].find("clip_2"), std::string::npos);

  {
    std::ofstream split((dir / "bad.txt").string());
    split << "no-such-scene\n";
  }
  o.split = (dir / "bad.txt").string();
  test::expect_error([&] { open_benchmark_scenes(o, dir / "data"); }, "bad.txt", "no-such-scene");
}

}  // namespace
TEST(Protocol, PointsOptionIsChecked) {
  EvalOptions o;
  o.points = "depth";
  EXPECT_NO_THROW(o.check());
  o.points = "both";
  EXPECT_THROW(o.check(), trig::Error);
}

}  // namespace trig::eval
