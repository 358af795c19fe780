// The chunked stream with an oracle predictor (ground-truth cameras and depth in place of the model):
// the placement in the drive frame must reproduce the ground truth exactly, with the prior by the
// odometry and without it by the robust Sim(3) chain — also when every segment comes in its own
// random similarity frame with 5 % gross outliers on its overlap.

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <random>
#include <set>

#include "tests/support/oracle_predictor.h"
#include "tests/support/shared_data.h"
#include "tests/support/synth_scene.h"
#include "trig/core/stats.h"
#include "trig/data/prepared.h"
#include "trig/data/sampler.h"
#include "trig/data/synth.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/transform.h"
#include "trig/infer/drive_writer.h"
#include "trig/infer/stream.h"
#include "trig/io/geometry_files.h"

namespace trig::infer {
namespace {

using test::OraclePredictor;

class CaptureSink : public StreamSink {
 public:
  void begin(const DriveInfo& i) override { info = i; }
  void frame(const EmittedFrame& f) override { frames.push_back(f); }
  void seam(const SeamStats& s) override { seams.push_back(s); }
  void end(const StreamSummary& s) override { summary = s; }
  DriveInfo info;
  std::vector<EmittedFrame> frames;
  std::vector<SeamStats> seams;
  StreamSummary summary;
};

struct Drive {
  test::ScratchDir dir;
  std::shared_ptr<data::PreparedScene> scene;
  StreamOptions options;
  Drive(int64_t frames = 10) {
    const auto so = test::one_scene(frames, 2, 3);
    const auto dirs = data::write_synthetic_scenes(dir / "drive", so, 1);
    scene = data::PreparedScene::open(dirs.at(0));
    options.segment = 4;
    options.overlap = 1;
    options.resize.width = 112;
    options.resize.height = 56;
  }
  // drive_from_cam of the ground truth: camera 0 at the first streamed timestamp is the drive frame.
  Eigen::Matrix4d gt_drive_from_cam(int64_t frame, int64_t camera) const {
    const auto& i = scene->info();
    const Eigen::Matrix4d w0 = i.frames[options.start].world_from_ego * i.cameras[0].ego_from_cam;
    return geometry::invert_rigid(w0) * i.frames[frame].world_from_ego * i.cameras[camera].ego_from_cam;
  }
  // Every view's GT points in the drive frame, straight from the scene (not through any segment).
  at::Tensor gt_points(int64_t frame) const { return gt_view_points(frame).first; }
  // [C,H,W,3] and the pixels with ground-truth depth [C,H,W].
  std::pair<at::Tensor, at::Tensor> gt_view_points(int64_t frame) const {
    data::ClipRef ref;
    ref.frames = {frame};
    ref.cameras = {0, 1};
    const auto clip = data::load_clip(*scene, ref, options.resize);
    std::vector<at::Tensor> out;
    for (int64_t c = 0; c < 2; ++c)
      out.push_back(geometry::points_in_ref_from_depth(clip.depth[0][c].to(at::kDouble), clip.intrinsics[0][c],
                                                       geometry::to_tensor(gt_drive_from_cam(frame, c))));
    return {at::stack(out), clip.depth[0] > 0};
  }
};

double max_abs(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b) { return (a - b).cwiseAbs().maxCoeff(); }

}  // namespace

TEST(Stream, SegmentPlanEmitsEveryTimestampOnce) {
  StreamOptions o;
  o.segment = 4;
  o.overlap = 1;
  auto plan = plan_segments(10, o);
  ASSERT_EQ(plan.size(), 3u);
  EXPECT_EQ(plan[1].begin, 3);
  EXPECT_EQ(plan[2].end, 10);
  // The last segment ends at the drive's end and overlaps its predecessor by more.
  o.overlap = 2;
  plan = plan_segments(9, o);
  ASSERT_EQ(plan.size(), 4u);
  EXPECT_EQ(plan[3].begin, 5);
  EXPECT_EQ(plan[3].emit_begin, 8);
  std::vector<int64_t> emitted;
  for (const auto& s : plan)
    for (int64_t f = s.emit_begin; f < s.end; ++f) emitted.push_back(f);
  EXPECT_EQ(emitted, (std::vector<int64_t>{0, 1, 2, 3, 4, 5, 6, 7, 8}));
  // --start and --max-frames; L = N is one segment; the default overlap is max(1, L/4).
  o.start = 2;
  o.max_frames = 4;
  plan = plan_segments(9, o);
  ASSERT_EQ(plan.size(), 1u);
  EXPECT_EQ(plan[0].begin, 2);
  EXPECT_EQ(plan[0].end, 6);
  o = StreamOptions{};
  o.segment = 8;
  EXPECT_EQ(o.overlap_or_default(), 2);
  o.segment = 3;
  EXPECT_EQ(o.overlap_or_default(), 1);
  // Bad input names the option.
  o = StreamOptions{};
  o.segment = 1;
  test::expect_error([&] { plan_segments(10, o); }, "", "--segment");
  o.segment = 4;
  o.overlap = 4;
  test::expect_error([&] { plan_segments(10, o); }, "", "--overlap");
  o.overlap = 0;
  test::expect_error([&] { plan_segments(10, o); }, "", "--overlap");
  o.overlap = 1;
  test::expect_error([&] { plan_segments(3, o); }, "", "fewer than one segment of 4");
  o.start = 10;
  test::expect_error([&] { plan_segments(10, o); }, "", "--start");
  o.start = -1;
  test::expect_error([&] { plan_segments(10, o); }, "", "--start");
}

TEST(Stream, PriorModeWithAnOraclePlacesEveryViewAtItsGroundTruth) {
  Drive d;
  d.options.start = 1;  // the drive frame is camera 0 at the first *streamed* timestamp
  d.options.max_frames = 9;
  OraclePredictor oracle;
  CaptureSink capture;
  DriveWriterOptions wo;
  wo.maps = false;
  wo.conf_quantile = 0;
  wo.voxel = 0;
  const auto out = d.dir / "out";
  DriveWriter writer(out, wo);
  const auto summary = run_stream(*d.scene, oracle, d.options, {&capture, &writer});
  EXPECT_EQ(summary.info.mode, "full");
  EXPECT_TRUE(summary.info.metric);
  ASSERT_EQ(capture.frames.size(), 9u);
  ASSERT_EQ(summary.seams.size(), 2u);
  for (size_t i = 0; i < capture.frames.size(); ++i) EXPECT_EQ(capture.frames[i].frame, static_cast<int64_t>(i + 1));
  // Poses: as emitted and as written to the TUM files, to 1e-9.
  for (int64_t c = 0; c < 2; ++c) {
    const auto tum = io::read_tum_trajectory(out / ("trajectory_CAM_0" + std::to_string(c) + ".tum"));
    ASSERT_EQ(tum.size(), 9u);
    for (size_t i = 0; i < tum.size(); ++i) {
      const auto& f = capture.frames[i];
      const Eigen::Matrix4d gt = d.gt_drive_from_cam(f.frame, c);
      EXPECT_LT(max_abs(geometry::to_matrix4d(f.world_from_cam[c]), gt), 1e-9) << "frame " << f.frame << " camera " << c;
      EXPECT_LT(max_abs(tum[i].world_from_cam, gt), 1e-9) << "frame " << f.frame << " camera " << c;
      EXPECT_NEAR(tum[i].timestamp_s, d.scene->info().frames[f.frame].timestamp_us * 1e-6, 1e-9);
    }
  }
  // Seams: the oracle's segments agree exactly.
  EXPECT_EQ(summary.seams[0].frames, 1);
  EXPECT_EQ(summary.seams[1].frames, 2);  // the last segment, [6, 10), ends at the drive's end
  for (const auto& s : summary.seams) {
    EXPECT_LT(s.rotation_deg, 1e-6);
    EXPECT_LT(s.translation, 1e-9);
    EXPECT_LT(s.depth_rel, 1e-12);
  }
  // The fused cloud (no filtering) is the GT points of every view's pixels with depth, in emission order.
  std::vector<at::Tensor> gt;
  for (const auto& f : capture.frames) {
    const auto [points, has_depth] = d.gt_view_points(f.frame);
    gt.push_back(points.index({has_depth}));
  }
  const auto cloud = io::read_ply(out / "drive.ply");
  const auto expected = at::cat(gt);
  ASSERT_EQ(cloud.points.size(0), expected.size(0));
  EXPECT_LT((cloud.points.to(at::kDouble) - expected).abs().max().item<double>(), 1e-4);  // float32 at ~100 m
  EXPECT_EQ(writer.points_written(), expected.size(0));
}

TEST(Stream, AlignedModeRecoversARandomSim3PerSegmentDespiteOutliers) {
  Drive d(12);
  d.options.prior = infer::PriorMode::kNone;
  d.options.overlap = 2;
  const auto plan = plan_segments(12, d.options);
  ASSERT_EQ(plan.size(), 5u);
  // Segment k's output in a random similarity frame T_k, with 5 % of its overlap points thrown 5–50 m.
  std::vector<geometry::Sim3> frames;
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  OraclePredictor oracle;
  int64_t outliers = 0;
  oracle.transform = [&](int64_t k, ClipPrediction& p) {
    geometry::Sim3 s;
    s.scale = std::exp(0.7 * u(rng));
    const auto axis = at::tensor({u(rng), u(rng), u(rng)}, at::kDouble);
    s.rotation = geometry::rotation_from_axis_angle(axis / axis.norm(), at::tensor(3.0 * u(rng), at::kDouble)).reshape({3, 3});
    s.translation = at::tensor({20 * u(rng), 20 * u(rng), 20 * u(rng)}, at::kDouble);
    frames.push_back(s);
    p.points = s.apply(p.points);
    p.depth = p.depth * s.scale;
    const auto ref_from_cam = geometry::invert_rigid(p.cam_from_ref);
    const auto r = at::matmul(s.rotation, geometry::rotation_of(ref_from_cam));
    const auto c = at::matmul(geometry::translation_of(ref_from_cam), s.rotation.t()) * s.scale + s.translation;
    p.cam_from_ref = geometry::invert_rigid(geometry::make_transform(r, c));
    if (k == 0) return;
    const int64_t shared = plan[k - 1].end - plan[k].begin;
    auto overlap = p.points.narrow(0, 0, shared).reshape({-1, 3});  // a view: writes go to p.points
    std::bernoulli_distribution pick(0.05);
    std::uniform_real_distribution<double> far(5, 50);
    for (int64_t i = 0; i < overlap.size(0); ++i) {
      if (!pick(rng)) continue;
      ++outliers;
      const auto dir = at::tensor({u(rng), u(rng), u(rng)}, at::kDouble);
      overlap[i] += dir / dir.norm() * far(rng) * s.scale;
    }
  };
  CaptureSink capture;
  const auto summary = run_stream(*d.scene, oracle, d.options, {&capture});
  EXPECT_EQ(summary.info.mode, "none");
  EXPECT_FALSE(summary.info.metric);
  EXPECT_GT(outliers, 1000);
  ASSERT_EQ(capture.frames.size(), 12u);
  ASSERT_EQ(frames.size(), 5u);
  // The output frame is segment 0's: T_0 applied to the GT drive frame.
  const auto& t0 = frames[0];
  const Eigen::Matrix4d r0 = geometry::to_matrix4d(geometry::make_transform(t0.rotation, at::zeros({3}, at::kDouble)));
  double worst_rot = 0, worst_pos = 0, worst_pts = 0;
  for (const auto& f : capture.frames) {
    for (int64_t c = 0; c < 2; ++c) {
      const Eigen::Matrix4d gt = d.gt_drive_from_cam(f.frame, c);
      const Eigen::Matrix4d got = geometry::to_matrix4d(f.world_from_cam[c]);
      worst_rot = std::max(worst_rot, (got.topLeftCorner<3, 3>() - r0.topLeftCorner<3, 3>() * gt.topLeftCorner<3, 3>()).cwiseAbs().maxCoeff());
      const auto expected_centre = t0.apply(geometry::to_tensor(gt).narrow(0, 0, 3).select(1, 3).unsqueeze(0))[0];
      const Eigen::Vector3d e(expected_centre[0].item<double>(), expected_centre[1].item<double>(), expected_centre[2].item<double>());
      worst_pos = std::max(worst_pos, (got.topRightCorner<3, 1>() - e).norm() / (1 + e.norm()));
    }
    const auto expected_points = t0.apply(d.gt_points(f.frame));
    worst_pts = std::max(worst_pts, (f.points.to(at::kDouble) - expected_points).abs().max().item<double>() / t0.scale);
    EXPECT_NEAR(f.scale, t0.scale / frames[f.segment].scale, 1e-9);
  }
  EXPECT_LT(worst_rot, 1e-6);
  EXPECT_LT(worst_pos, 1e-6);
  EXPECT_LT(worst_pts, 1e-6);
  // Every seam rejected its outliers and agrees.
  ASSERT_EQ(summary.seams.size(), 4u);
  for (const auto& s : summary.seams) {
    EXPECT_GT(s.align_inliers, 0);
    EXPECT_LT(s.align_inliers, 2 * s.frames * 56 * 112);
    EXPECT_LT(s.translation, 1e-6);
    EXPECT_LT(s.depth_rel, 1e-6);
  }
}

TEST(CausalStream, SegmentPlanEmitsEveryTimestampOnceFromTheOlderSegment) {
  StreamOptions o;
  o.segment = 4;
  o.overlap = 1;
  auto plan = plan_causal_segments(10, o);
  ASSERT_EQ(plan.size(), 3u);
  EXPECT_EQ(plan[1].begin, 3);
  EXPECT_EQ(plan[1].emit_begin, 4);  // the newer segment warms up on [3, 4) while segment 0 emits it
  EXPECT_EQ(plan[2].end, 10);
  o.overlap = 2;
  plan = plan_causal_segments(11, o);
  std::vector<int64_t> emitted;
  for (size_t k = 0; k < plan.size(); ++k) {
    const int64_t until = k + 1 < plan.size() ? plan[k + 1].emit_begin : plan[k].end;
    EXPECT_LE(until, plan[k].end);
    for (int64_t f = plan[k].emit_begin; f < until; ++f) emitted.push_back(f);
  }
  EXPECT_EQ(emitted, (std::vector<int64_t>{0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10}));
  // A drive shorter than one segment is one segment (the causal stream needs no full clip).
  EXPECT_EQ(plan_causal_segments(3, o).size(), 1u);
  o.overlap = 4;
  test::expect_error([&] { plan_causal_segments(10, o); }, "", "--overlap");
  // O > L/2 would keep three segments live: refused, while O = L/2 holds two.
  o.overlap = 3;
  test::expect_error([&] { plan_causal_segments(10, o); }, "", "--overlap <= --segment / 2 = 2, got 3");
  EXPECT_NO_THROW(plan_segments(10, o));  // the chunked stream has no such bound
  o.overlap = 2;
  EXPECT_NO_THROW(plan_causal_segments(10, o));
  // Only -1 means the default: any other negative overlap is an error, not the default.
  o.overlap = -3;
  test::expect_error([&] { plan_causal_segments(10, o); }, "", "--overlap");
  test::expect_error([&] { plan_segments(10, o); }, "", "--overlap");
}

// The causal runner with the oracle, in all three prior modes: every timestamp emitted once, in order,
// as it is read, at its ground-truth pose (prior: by the odometry; rig: by chaining the older
// segment's predicted anchor pose; aligned: by the overlap Sim(3) of each segment's random frame).
TEST(CausalStream, EveryModePlacesTheOracleAtTheGroundTruth) {
  for (const auto prior : {PriorMode::kFull, PriorMode::kRig, PriorMode::kNone}) {
    Drive d(11);
    d.options.prior = prior;
    d.options.overlap = 2;
    test::OracleStepPredictor oracle;
    std::vector<geometry::Sim3> frames;
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<double> u(-1, 1);
    if (prior == PriorMode::kNone) {
      oracle.transform = [&](int64_t k, ClipPrediction& p) {
        while (static_cast<int64_t>(frames.size()) <= k) {
          geometry::Sim3 s;
          s.scale = std::exp(0.5 * u(rng));
          const auto axis = at::tensor({u(rng), u(rng), u(rng)}, at::kDouble);
          s.rotation = geometry::rotation_from_axis_angle(axis / axis.norm(), at::tensor(2.0 * u(rng), at::kDouble)).reshape({3, 3});
          s.translation = at::tensor({10 * u(rng), 10 * u(rng), 10 * u(rng)}, at::kDouble);
          frames.push_back(s);
        }
        const auto& s = frames[k];
        p.points = s.apply(p.points);
        p.depth = p.depth * s.scale;
        const auto ref_from_cam = geometry::invert_rigid(p.cam_from_ref);
        const auto r = at::matmul(s.rotation, geometry::rotation_of(ref_from_cam));
        const auto c = at::matmul(geometry::translation_of(ref_from_cam), s.rotation.t()) * s.scale + s.translation;
        p.cam_from_ref = geometry::invert_rigid(geometry::make_transform(r, c));
      };
    }
    CaptureSink capture;
    const auto summary = run_causal_stream(*d.scene, oracle, d.options, {&capture});
    const std::string what = prior_mode_name(prior);
    EXPECT_EQ(summary.info.stream_mode, "causal");
    EXPECT_EQ(summary.info.mode, prior_mode_name(prior));
    EXPECT_EQ(summary.info.metric, prior != PriorMode::kNone);
    ASSERT_EQ(capture.frames.size(), 11u) << what;
    EXPECT_EQ(summary.latency_seconds.size(), 11u) << what;  // one latency sample per timestamp
    EXPECT_EQ(oracle.sessions, 5) << what;                    // [0,4) [2,6) [4,8) [6,10) [8,11)
    ASSERT_EQ(summary.seams.size(), 4u) << what;
    for (const auto& s : summary.seams) EXPECT_LT(s.translation, 1e-6) << what;
    double worst = 0;
    for (size_t i = 0; i < capture.frames.size(); ++i) {
      const auto& f = capture.frames[i];
      EXPECT_EQ(f.frame, static_cast<int64_t>(i)) << what;
      for (int64_t c = 0; c < 2; ++c) {
        Eigen::Matrix4d gt = d.gt_drive_from_cam(f.frame, c);
        if (prior == PriorMode::kNone) {  // segment 0's frame: T_0 applied to the drive frame
          const auto& t0 = frames[0];
          gt.topLeftCorner<3, 3>() = geometry::to_matrix4d(geometry::make_transform(t0.rotation, at::zeros({3}, at::kDouble)))
                                         .topLeftCorner<3, 3>() * gt.topLeftCorner<3, 3>();
          const auto centre = t0.apply(geometry::to_tensor(d.gt_drive_from_cam(f.frame, c)).narrow(0, 0, 3).select(1, 3).unsqueeze(0))[0];
          gt.topRightCorner<3, 1>() = Eigen::Vector3d(centre[0].item<double>(), centre[1].item<double>(), centre[2].item<double>());
        }
        worst = std::max(worst, max_abs(geometry::to_matrix4d(f.world_from_cam[c]), gt));
      }
    }
    EXPECT_LT(worst, 1e-6) << what;
  }
}

// A seam whose overlap carries no confident point cannot be fitted: the stream goes on, chaining that
// segment to where the previous one placed its first view (exact for the oracle), flags the seam, and
// fails only when every seam failed. The same in both runners.
TEST(Stream, ADegenerateSeamIsChainedAndFlaggedNotFatal) {
  for (const bool causal : {false, true}) {
    for (const bool every : {false, true}) {
      Drive d(10);
      d.options.prior = PriorMode::kNone;
      d.options.overlap = 2;
      const auto blind = [&](int64_t k, ClipPrediction& p) {
        if (k == 0 || (!every && k != 2)) return;
        // The overlap views: the first 2 timestamps of a chunked segment, the warm-up steps of a causal one.
        if (causal) {
          if (p.frame_index[0].item<int64_t>() < (k * 2) + 2) p.points_conf.zero_();
        } else {
          p.points_conf.narrow(0, 0, 2).zero_();
        }
      };
      CaptureSink capture;
      const auto what = std::string(causal ? "causal" : "chunked") + (every ? ", every seam" : ", seam 2");
      auto run = [&] {
        if (causal) {
          test::OracleStepPredictor oracle;
          oracle.transform = blind;
          return run_causal_stream(*d.scene, oracle, d.options, {&capture});
        }
        OraclePredictor oracle;
        oracle.transform = blind;
        return run_stream(*d.scene, oracle, d.options, {&capture});
      };
      if (every) {
        test::expect_error(run, d.scene->info().scene, "every seam");
        continue;
      }
      const auto summary = run();
      ASSERT_EQ(capture.frames.size(), 10u) << what;
      ASSERT_GE(summary.seams.size(), 3u) << what;
      for (const auto& s : summary.seams)
        EXPECT_EQ(s.failure.empty(), s.segment != 2) << what << ": seam " << s.segment << " " << s.failure;
      double worst = 0;
      for (const auto& f : capture.frames)
        for (int64_t c = 0; c < 2; ++c)
          worst = std::max(worst, max_abs(geometry::to_matrix4d(f.world_from_cam[c]), d.gt_drive_from_cam(f.frame, c)));
      EXPECT_LT(worst, 1e-6) << what;
    }
  }
}

// The fused stream's worst pose error against the truth (every view) and the odometry's own worst
// camera-0 position error, over the captured frames (each must carry the odometry fed in).
std::pair<double, double> fused_errors(const CaptureSink& capture, const Drive& d) {
  double worst = 0, odometry_worst = 0;
  for (const auto& f : capture.frames) {
    for (int64_t c = 0; c < 2; ++c)
      worst = std::max(worst, (geometry::to_matrix4d(f.world_from_cam[c]) - d.gt_drive_from_cam(f.frame, c)).cwiseAbs().maxCoeff());
    EXPECT_TRUE(f.odometry_drive_from_cam0.has_value());
    if (!f.odometry_drive_from_cam0) continue;
    odometry_worst = std::max(odometry_worst, (f.odometry_drive_from_cam0->topRightCorner<3, 1>() -
                                               d.gt_drive_from_cam(f.frame, 0).topRightCorner<3, 1>()).norm());
  }
  return {worst, odometry_worst};
}

// Fused mode: the scene's poses drifted by 5 % and 1 °/100 m are the odometry, the oracle's motion is
// exact: the pose graph puts every view back on the ground truth while the odometry alone is metres
// off; the writer reports the odometry's own error beside the output's; the options are checked.
TEST(Stream, FusedModeCorrectsADriftingOdometryWithExactModelMotion) {
  Drive d(24);
  d.options.overlap = 1;
  d.options.odometry_drift = {5, 1, 0};
  d.options.simulate_drift = true;
  d.options.model_sigma_m = 1e-5;
  d.options.model_sigma_deg = 1e-5;
  d.options.fusion_window = 8;
  OraclePredictor oracle;
  CaptureSink capture;
  test::ScratchDir out;
  DriveWriter writer(out / "w", DriveWriterOptions{});
  const auto summary = run_stream(*d.scene, oracle, d.options, {&capture, &writer});
  EXPECT_EQ(summary.info.mode, "fused");
  EXPECT_TRUE(summary.info.metric);
  ASSERT_EQ(capture.frames.size(), 24u);
  const auto [worst, odometry_worst] = fused_errors(capture, d);
  std::printf("fused: worst pose error %.2e; the drifting odometry's worst position error %.3f m\n", worst, odometry_worst);
  EXPECT_GT(odometry_worst, 1.0);
  EXPECT_LT(worst, 1e-4);
  const auto stats = nlohmann::json::parse(test::read_bytes(out / "w" / "stream_stats.json"));
  EXPECT_EQ(stats["mode"], "fused");
  EXPECT_GT(stats["odometry"]["ate_vs_scene_m"].get<double>(), 0.5);
  EXPECT_LT(stats["odometry"]["output_ate_vs_scene_m"].get<double>(), 1e-3);
  EXPECT_EQ(io::read_tum_trajectory(out / "w" / ("odometry_" + summary.info.cameras[0] + ".tum")).size(), 24u);
  // Exact odometry (0,0) is prior mode, unchanged; a drift needs the full prior and the chunked stream.
  StreamOptions bad = d.options;
  bad.prior = PriorMode::kRig;
  test::expect_error([&] { plan_segments(24, bad); }, "", "--odometry-drift");
  bad = d.options;
  bad.fusion_window = 2;
  test::expect_error([&] { plan_segments(24, bad); }, "", "--fusion-window");
  bad = d.options;
  bad.odometry_drift = {};
  test::expect_error([&] { plan_segments(24, bad); }, "", "--simulate-drift");
}

// The causal stream fuses the same way, one timestamp at a time (an incremental fixed-lag graph): with
// exact model motion every view is back on the ground truth as soon as it is emitted, and with the
// odometry exact (0,0) the causal stream is the full-prior one, unchanged.
TEST(Stream, CausalFusedModeCorrectsADriftingOdometryTimestampByTimestamp) {
  Drive d(24);
  d.options.segment = 6;
  d.options.overlap = 2;
  d.options.odometry_drift = {5, 1, 3};
  d.options.simulate_drift = true;
  d.options.model_sigma_m = 1e-5;
  d.options.model_sigma_deg = 1e-5;
  d.options.fusion_window = 8;
  test::OracleStepPredictor stepper;
  CaptureSink capture;
  test::ScratchDir out;
  DriveWriter writer(out / "w", DriveWriterOptions{});
  const auto summary = run_causal_stream(*d.scene, stepper, d.options, {&capture, &writer});
  EXPECT_EQ(summary.info.mode, "fused");
  EXPECT_EQ(summary.info.stream_mode, "causal");
  ASSERT_EQ(capture.frames.size(), 24u);
  EXPECT_EQ(summary.latency_seconds.size(), 24u);
  const auto [worst, odometry_worst] = fused_errors(capture, d);
  std::printf("causal fused: worst pose error %.2e; the drifting odometry's worst position error %.3f m\n", worst, odometry_worst);
  EXPECT_GT(odometry_worst, 1.0);
  EXPECT_LT(worst, 1e-4);
  const auto stats = nlohmann::json::parse(test::read_bytes(out / "w" / "stream_stats.json"));
  EXPECT_EQ(stats["mode"], "fused");
  EXPECT_LT(stats["odometry"]["output_ate_vs_scene_m"].get<double>(), 1e-3);
  // Without the fusion the causal rig-only chain from the same drifting odometry is not what is fused:
  // the exact odometry gives the full-prior stream, frame for frame.
  StreamOptions exact = d.options;
  exact.odometry_drift = {};
  exact.simulate_drift = false;
  CaptureSink plain;
  run_causal_stream(*d.scene, stepper, exact, {&plain});
  ASSERT_EQ(plain.frames.size(), 24u);
  const auto plain_worst = fused_errors(plain, d).first;  // the full prior carries the odometry too
  EXPECT_LT(plain_worst, 1e-6);
}

// The length calibration against its closed form: camera 0 of every timestamp ends at its predicted
// pose with the translation divided by the factor (the rotation unchanged), every other view keeps
// its pose relative to camera 0 (the rig), and the points stay those of the unchanged depth seen
// from the moved views.
TEST(Stream, ScalingTheEgoMotionMovesEachTimestampRigidly) {
  Drive d(6);
  data::ClipRef ref;
  ref.frames = {0, 2, 4};
  ref.cameras = {0, 1};
  const auto clip = data::load_clip(*d.scene, ref, d.options.resize);
  test::OraclePredictor oracle;
  const auto before = oracle.predict(clip, PriorMode::kRig);
  auto after = before;
  scale_ego_motion(after, 1.6);
  EXPECT_TRUE(at::equal(after.depth, before.depth));
  double camera0 = 0, rig = 0, points = 0;
  for (int64_t t = 0; t < 3; ++t) {
    const Eigen::Matrix4d b0 = geometry::invert_rigid(geometry::to_matrix4d(before.cam_from_ref[t][0]));
    const Eigen::Matrix4d a0 = geometry::invert_rigid(geometry::to_matrix4d(after.cam_from_ref[t][0]));
    Eigen::Matrix4d want = b0;
    want.topRightCorner<3, 1>() /= 1.6;
    camera0 = std::max(camera0, (a0 - want).cwiseAbs().maxCoeff());
    const Eigen::Matrix4d b1 = geometry::to_matrix4d(before.cam_from_ref[t][1]) * b0;  // cam1_from_cam0
    const Eigen::Matrix4d a1 = geometry::to_matrix4d(after.cam_from_ref[t][1]) * a0;
    rig = std::max(rig, (a1 - b1).cwiseAbs().maxCoeff());
    const auto from_depth = geometry::points_in_ref_from_depth(after.depth[t], clip.intrinsics[t].to(at::kDouble),
                                                               geometry::invert_rigid(after.cam_from_ref[t]));
    points = std::max(points, (from_depth - after.points[t]).abs().max().item<double>());
  }
  EXPECT_LT(camera0, 1e-12);
  EXPECT_LT(rig, 1e-12);
  EXPECT_LT(points, 1e-9);
  EXPECT_GT((before.cam_from_ref - after.cam_from_ref).abs().max().item<double>(), 0.1);  // it moved
  auto same = before;
  scale_ego_motion(same, 1.0);
  EXPECT_TRUE(at::equal(same.cam_from_ref, before.cam_from_ref));
  test::expect_error([&] { scale_ego_motion(same, 0.0); }, "", "--model-length-factor");
}

// A model whose every motion is 1.6× too long (the oracle's, stretched): the rig-only chain with the
// calibration --model-length-factor 1.6 is back on the ground truth, without it metres off; the
// factor is refused where the motion is not the model's.
TEST(Stream, TheLengthFactorCalibratesARigOnlyStream) {
  Drive d(16);
  d.options.prior = PriorMode::kRig;
  test::OraclePredictor oracle;
  oracle.transform = [](int64_t, ClipPrediction& p) { scale_ego_motion(p, 1 / 1.6); };
  auto worst = [&](double factor) {
    d.options.model_length_factor = factor;
    CaptureSink capture;
    run_stream(*d.scene, oracle, d.options, {&capture});
    EXPECT_EQ(capture.frames.size(), 16u);
    double w = 0;
    for (const auto& f : capture.frames)
      for (int64_t c = 0; c < 2; ++c)
        w = std::max(w, (geometry::to_matrix4d(f.world_from_cam[c]) - d.gt_drive_from_cam(f.frame, c)).cwiseAbs().maxCoeff());
    return w;
  };
  const double calibrated = worst(1.6), raw = worst(1.0);
  std::printf("rig only, motion 1.6x long: worst pose error %.2e calibrated, %.3f m raw\n", calibrated, raw);
  EXPECT_LT(calibrated, 1e-6);
  EXPECT_GT(raw, 0.5);
  StreamOptions bad = d.options;
  bad.prior = PriorMode::kFull;
  bad.model_length_factor = 1.6;
  test::expect_error([&] { plan_segments(16, bad); }, "", "--model-length-factor");
  bad.prior = PriorMode::kRig;
  bad.model_length_factor = -1;
  test::expect_error([&] { plan_segments(16, bad); }, "", "--model-length-factor");
}

// The odometry reads every distance 5 % long and the model's motion, 1.6× long, is calibrated (and its
// scale estimated, --estimate-odometry-scale): with
// model edges as uncertain as the odometry's (σ 0.1 m a step), the fused track is back on the ground
// truth to centimetres and the scale the graph estimated (stream_stats.json) is the drift's 1 ± 0.05,
// up to the pull of its prior (log s ~ N(0, 0.05²)): a posterior σ of 0.013 leaves (0.013/0.05)² ≈ 7 %
// of the bias, 0.0035.
TEST(Stream, FusedModeEstimatesTheOdometrysScaleFromTheCalibratedModelMotion) {
  Drive d(24);
  d.options.odometry_drift = {5, 0, 4};
  d.options.simulate_drift = true;
  d.options.model_sigma_m = 0.1;
  d.options.model_sigma_deg = 1;
  d.options.fusion_window = 8;
  d.options.model_length_factor = 1.6;
  d.options.estimate_odometry_scale = true;
  test::OraclePredictor oracle;
  oracle.transform = [](int64_t, ClipPrediction& p) { scale_ego_motion(p, 1 / 1.6); };
  CaptureSink capture;
  test::ScratchDir out;
  DriveWriter writer(out / "w", DriveWriterOptions{});
  const auto summary = run_stream(*d.scene, oracle, d.options, {&capture, &writer});
  const auto [worst, odometry_worst] = fused_errors(capture, d);
  const double s_true = 1 + 0.05 * d.options.odometry_drift.scale_sign();
  std::printf("fused, scale estimated: worst pose error %.4f m (odometry %.3f m), scale %.5f (true %.2f) +- %.4f\n", worst,
              odometry_worst, summary.odometry_scale, s_true, summary.odometry_scale_sigma);
  EXPECT_GT(odometry_worst, 1.0);
  EXPECT_LT(worst, 0.02 * odometry_worst);
  EXPECT_NEAR(summary.odometry_scale, s_true, 0.005);
  EXPECT_LT(summary.odometry_scale_sigma, 0.05);  // the prior alone: the drive told it more
  const auto stats = nlohmann::json::parse(test::read_bytes(out / "w" / "stream_stats.json"));
  EXPECT_EQ(stats["odometry"]["estimated_scale"]["scale"].get<double>(), summary.odometry_scale);
  EXPECT_EQ(stats["model_length_factor"].get<double>(), 1.6);
  // Without the scale in the state the graph keeps part of the odometry's bias (σ_odometry ≈ σ_model).
  d.options.estimate_odometry_scale = false;
  CaptureSink fixed;
  const auto plain = run_stream(*d.scene, oracle, d.options, {&fixed});
  const double fixed_worst = fused_errors(fixed, d).first;
  std::printf("fused, scale as the odometry reads it: worst pose error %.3f m\n", fixed_worst);
  EXPECT_EQ(plain.odometry_scale, 1.0);
  EXPECT_GT(fixed_worst, 5 * worst);
  StreamOptions bad = d.options;
  bad.estimate_odometry_scale = true;
  bad.odometry_drift = {0, 1, 0};
  test::expect_error([&] { plan_segments(24, bad); }, "", "--estimate-odometry-scale");
}

TEST(Stream, QuantileOfLargeInputsMatchesATenOnSmallOnes) {
  const auto v = at::randn({100001}, at::kDouble);
  for (double q : {0.0, 0.25, 0.5, 0.9, 1.0}) EXPECT_DOUBLE_EQ(quantile_of(v, q), at::quantile(v, q).item<double>()) << q;
  // Past at::quantile's 2^24 limit: against a full sort.
  const int64_t n = (int64_t{1} << 24) + 3;
  const auto big = at::rand({n});
  const auto sorted = std::get<0>(big.sort());
  const double pos = 0.5 * static_cast<double>(n - 1);
  const auto lo = static_cast<int64_t>(pos);
  const double expected = sorted[lo].item<double>() + (pos - lo) * (sorted[lo + 1].item<double>() - sorted[lo].item<double>());
  EXPECT_DOUBLE_EQ(quantile_of(big, 0.5), expected);
  EXPECT_THROW(at::quantile(big, 0.5), c10::Error);  // why quantile_of exists
  test::expect_error([&] { quantile_of(at::empty({0}), 0.5); }, "", "quantile");
}

}  // namespace trig::infer
