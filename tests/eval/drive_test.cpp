// Drive metrics against values computed by hand on analytic trajectories.

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <cstdio>
#include <functional>
#include <sstream>
#include <nlohmann/json.hpp>

#include "tests/support/oracle_predictor.h"
#include "tests/support/shared_data.h"
#include "tests/support/synth_scene.h"
#include "trig/data/prepared.h"
#include "trig/data/synth.h"
#include "trig/infer/drive_writer.h"
#include "trig/eval/drive.h"
#include "trig/geometry/odometry_drift.h"
#include "trig/geometry/transform.h"

namespace trig::eval {
namespace {

Eigen::Matrix4d pose(double yaw, const Eigen::Vector3d& t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()).toRotationMatrix();
  m.topRightCorner<3, 1>() = t;
  return m;
}

// A straight drive along z at 1 m per frame (camera axes: z forward, y down).
std::vector<Eigen::Matrix4d> straight(int n, double metres_per_frame = 1.0) {
  std::vector<Eigen::Matrix4d> out;
  for (int i = 0; i < n; ++i) out.push_back(pose(0, {0, 0, metres_per_frame * i}));
  return out;
}

}  // namespace

TEST(DriveMetrics, AteOnACircle) {
  // GT: 72 centres on a circle of radius 10 about the origin (x–z plane).
  const int n = 72;
  auto gt = at::empty({n, 3}, at::kDouble);
  for (int i = 0; i < n; ++i) {
    const double a = 2 * M_PI * i / n;
    gt[i][0] = 10 * std::cos(a);
    gt[i][1] = 0;
    gt[i][2] = 10 * std::sin(a);
  }
  // Shifted by (3, 0, 4): unaligned RMSE 5, zero after SE(3) and Sim(3).
  auto r = absolute_trajectory_error(gt + at::tensor({3.0, 0.0, 4.0}, at::kDouble), gt);
  EXPECT_NEAR(r.unaligned, 5.0, 1e-12);
  EXPECT_NEAR(r.se3, 0.0, 1e-9);
  EXPECT_NEAR(r.sim3, 0.0, 1e-9);
  EXPECT_NEAR(r.sim3_scale, 1.0, 1e-12);
  // Twice as large: unaligned RMSE 10 (every point 10 m out); the best rigid fit leaves the two
  // concentric circles 10 m apart; the Sim(3) fit undoes it with scale 1/2.
  r = absolute_trajectory_error(gt * 2, gt);
  EXPECT_NEAR(r.unaligned, 10.0, 1e-12);
  EXPECT_NEAR(r.se3, 10.0, 1e-9);
  EXPECT_NEAR(r.sim3, 0.0, 1e-9);
  EXPECT_NEAR(r.sim3_scale, 0.5, 1e-12);
  EXPECT_EQ(r.poses, n);
  test::expect_error([&] { absolute_trajectory_error(gt, gt.narrow(0, 0, 3)); }, "", "one shape");
}

TEST(DriveMetrics, RpeOfAStraightLineWithAKnownDrift) {
  const int n = 301;
  const auto gt = straight(n);
  const std::vector<double> lengths{10, 20};
  // A scale drift: 2 % too long. The KITTI sub-sequence for ℓ ends at the first frame beyond ℓ, here
  // ℓ + 1 metres on, so t_err = 0.02 (ℓ + 1) / ℓ, and there are n − 1 − ℓ first frames per length.
  auto r = relative_pose_error(straight(n, 1.02), gt, lengths);
  double sum = 0;
  int64_t pairs = 0;
  for (double l : lengths) {
    sum += (n - 1 - l) * 0.02 * (l + 1) / l;
    pairs += static_cast<int64_t>(n - 1 - l);
  }
  EXPECT_EQ(r.pairs, pairs);
  EXPECT_NEAR(r.translation_pct, 100 * sum / pairs, 1e-9);
  EXPECT_NEAR(r.rotation_deg_per_100m, 0.0, 1e-9);
  EXPECT_NEAR(r.per_length.at(10).first, 100 * 0.02 * 11 / 10, 1e-9);
  // A heading drift of 0.001 rad per metre (positions exact): r_err = 0.001 (ℓ + 1) / ℓ rad/m.
  std::vector<Eigen::Matrix4d> drift;
  for (int i = 0; i < n; ++i) drift.push_back(pose(0.001 * i, {0, 0, 1.0 * i}));
  r = relative_pose_error(drift, gt, lengths);
  double rsum = 0;
  for (double l : lengths) rsum += (n - 1 - l) * 0.001 * (l + 1) / l;
  EXPECT_NEAR(r.rotation_deg_per_100m, 100 * rsum / pairs * 180 / M_PI, 1e-9);
  // Exact poses: zero; a drive shorter than every length: NaN, no pairs; step 10 keeps every 10th start.
  r = relative_pose_error(gt, gt, lengths);
  EXPECT_NEAR(r.translation_pct, 0.0, 1e-12);
  r = relative_pose_error(straight(5), straight(5), lengths);
  EXPECT_EQ(r.pairs, 0);
  EXPECT_TRUE(std::isnan(r.translation_pct));
  r = relative_pose_error(straight(n, 1.02), gt, {10}, 10);
  EXPECT_EQ(r.pairs, 29);  // first frames 0, 10, ..., 280 (290 + 11 > 300)
  test::expect_error([&] { relative_pose_error(gt, straight(3), lengths); }, "", "as many");
}

namespace {

// A planar drive in the ego's x–y plane (FLU, yaw about +z): n frames, each step a chord `step` at
// angle `turn`/2 followed by a yaw of `turn` (turn 0: a straight line along x).
std::vector<Eigen::Matrix4d> planar_drive(int n, double step, double turn) {
  std::vector<Eigen::Matrix4d> out{Eigen::Matrix4d::Identity()};
  for (int i = 1; i < n; ++i) {
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    m.topLeftCorner<3, 3>() = Eigen::AngleAxisd(turn, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    m.topRightCorner<3, 1>() = step * Eigen::Vector3d(std::cos(turn / 2), std::sin(turn / 2), 0);
    out.push_back(out.back() * m);
  }
  return out;
}

// m constant planar steps (chord v at angle a, then yaw ψ) compose to the position Σ_k R(kψ)·v: the
// geometric series e^{i(m−1)ψ/2} sin(mψ/2) / sin(ψ/2) times v (m for ψ = 0), as a complex number.
std::complex<double> composed(int m, double v, double a, double psi) {
  const std::complex<double> step = std::polar(v, a);
  if (std::abs(psi) < 1e-15) return step * static_cast<double>(m);
  return step * std::polar(std::sin(m * psi / 2) / std::sin(psi / 2), (m - 1) * psi / 2);
}

// KITTI's RPE of the drifted odometry in closed form: on a drive of constant steps every sub-sequence
// of m steps has the same error; m is the first step count whose ground-truth length exceeds ℓ; the
// means over (i, ℓ) weight each ℓ by its n − m first frames.
std::pair<double, double> closed_form_rpe(int n, double step, double turn, const geometry::OdometryDrift& d,
                                          const std::vector<double>& lengths) {
  const double b = d.scale_sign() * d.scale_pct / 100, kappa = d.heading_sign() * d.heading_deg_per_100m / 100 * M_PI / 180;
  double t_sum = 0, r_sum = 0;
  int64_t pairs = 0;
  for (double l : lengths) {
    const int m = static_cast<int>(std::floor(l / step)) + 1;
    const auto g = composed(m, step, turn / 2, turn), p = composed(m, (1 + b) * step, turn / 2, turn + kappa * step);
    t_sum += (n - m) * std::abs(g - p) / l;
    r_sum += (n - m) * std::abs(m * kappa * step) / l;
    pairs += n - m;
  }
  return {100 * t_sum / pairs, 100 * r_sum / pairs * 180 / M_PI};
}

}  // namespace

// The drift model gives the RPE it states: the closed form of its bias on a straight line and on a
// circle; scale bias alone is p·(ℓ + step)/ℓ % on a line (KITTI's sub-sequence overshoots ℓ by one
// step); seeded, deterministic, and the exact drift changes nothing.
TEST(OdometryDrift, GivesTheStatedRpeOnALineAndACircle) {
  const std::vector<double> lengths{25, 50, 100};
  for (const double turn : {0.0, 0.02}) {
    const auto gt = planar_drive(400, 1.0, turn);
    for (const auto& [pct, deg] : std::vector<std::pair<double, double>>{{5, 0}, {0, 1}, {5, 0.25}, {1, 0.1}}) {
      for (const uint64_t seed : {0u, 1u, 7u}) {
        geometry::OdometryDrift d{pct, deg, seed};
        const auto odo = geometry::drift_odometry(gt, d);
        ASSERT_EQ(odo.size(), gt.size());
        EXPECT_TRUE(odo[0].isApprox(gt[0]));
        const auto r = relative_pose_error(odo, gt, lengths);
        const auto [t, rot] = closed_form_rpe(400, 1.0, turn, d, lengths);
        SCOPED_TRACE(testing::Message() << "turn " << turn << ", drift " << pct << " %, " << deg << " deg/100 m, seed " << seed);
        EXPECT_NEAR(r.translation_pct, t, 1e-6 * std::max(1.0, t));
        EXPECT_NEAR(r.rotation_deg_per_100m, rot, 1e-6 * std::max(1.0, rot));
        if (deg == 0 && turn == 0) {
          double expect = 0;
          int64_t pairs = 0;
          for (double l : lengths) expect += (400 - l - 1) * pct * (l + 1) / l, pairs += static_cast<int64_t>(400 - l - 1);
          EXPECT_NEAR(r.translation_pct, expect / pairs, 1e-9);
        }
        if (pct == 0 && turn == 0) {
          double expect = 0;
          int64_t pairs = 0;
          for (double l : lengths) expect += (400 - l - 1) * deg * (l + 1) / l, pairs += static_cast<int64_t>(400 - l - 1);
          EXPECT_NEAR(r.rotation_deg_per_100m, expect / pairs, 1e-9);
        }
        // Deterministic: the same seed, the same odometry.
        EXPECT_TRUE(geometry::drift_odometry(gt, d).back().isApprox(odo.back(), 1e-15));
      }
    }
    EXPECT_TRUE(geometry::drift_odometry(gt, {}).back().isApprox(gt.back(), 0));
  }
  // Some seed flips each sign.
  bool minus_scale = false, minus_heading = false;
  for (uint64_t seed = 0; seed < 16; ++seed) {
    minus_scale |= geometry::OdometryDrift{1, 1, seed}.scale_sign() < 0;
    minus_heading |= geometry::OdometryDrift{1, 1, seed}.heading_sign() < 0;
  }
  EXPECT_TRUE(minus_scale && minus_heading);
}

// --odometry-drift PCT,DEG: one clear line for each bad form.
TEST(OdometryDrift, ParsesPctDegAndNamesTheOption) {
  const auto d = geometry::parse_odometry_drift("5,0.25");
  EXPECT_DOUBLE_EQ(d.scale_pct, 5);
  EXPECT_DOUBLE_EQ(d.heading_deg_per_100m, 0.25);
  EXPECT_TRUE(geometry::parse_odometry_drift("0,0").exact());
  for (const auto& [text, word] : std::vector<std::pair<std::string, std::string>>{
           {"-1,0", "must be >= 0"}, {"1,-0.5", "must be >= 0"}, {"5", "expected PCT,DEG"}, {"5,0.25,1", "expected PCT,DEG"},
           {"five,1", "not a number"}, {"1,", "not a number"}, {"nan,1", "not a number"}, {"150,0", "is not odometry"}})
    test::expect_error([&] { geometry::parse_odometry_drift(text); }, "", word);
  test::expect_error([&] { geometry::parse_odometry_drift("x,1"); }, "", "--odometry-drift");
}

TEST(DriveMetrics, BadOptionsNameTheField) {
  DriveEvalOptions o;
  o.rpe_lengths = {};
  test::expect_error([&] { o.check(); }, "", "rpe_lengths");
  o = DriveEvalOptions{};
  o.block_frames = 0;
  test::expect_error([&] { o.check(); }, "", "block_frames");
  o = DriveEvalOptions{};
  o.max_depth = 0.5;
  test::expect_error([&] { o.check(); }, "", "max_depth");
}

namespace {

// A 2-camera synthetic drive streamed by the oracle (prior mode) into `out`.
std::shared_ptr<data::PreparedScene> oracle_stream(const test::ScratchDir& dir, const std::filesystem::path& out,
                                                   double voxel) {
  const auto so = test::one_scene(24, 2, 21);
  auto scene = data::PreparedScene::open(data::write_synthetic_scenes(dir / "drive", so, 1).at(0));
  infer::StreamOptions o;
  o.segment = 4;
  o.overlap = 1;
  o.resize.width = 112;
  o.resize.height = 56;
  infer::DriveWriterOptions wo;
  wo.conf_quantile = 0;
  wo.voxel = voxel;
  infer::DriveWriter writer(out, wo);
  test::OraclePredictor oracle;
  infer::run_stream(*scene, oracle, o, {&writer});
  return scene;
}

}  // namespace

TEST(DriveEval, AnOracleStreamScoresPerfectly) {
  test::ScratchDir dir;
  const auto out = dir / "stream";
  const auto scene = oracle_stream(dir, out, 0);
  DriveEvalOptions o;
  o.voxel = 0;
  o.rpe_lengths = {20, 50};
  const auto r = evaluate_drive(*scene, out, o);
  EXPECT_EQ(r.mode, "full");
  EXPECT_TRUE(r.metric);
  // The scene's own poses were the input (prior mode): the odometry's error is 0, the echo reads as one.
  ASSERT_TRUE(r.has_odometry);
  EXPECT_LT(r.odometry_ate.unaligned, 1e-5);
  EXPECT_LT(r.odometry_rpe.translation_pct, 1e-4);
  EXPECT_EQ(r.frames, 24);
  EXPECT_EQ(r.views, 48);
  EXPECT_LT(r.ate.unaligned, 1e-9);
  EXPECT_LT(r.ate.sim3, 1e-9);
  EXPECT_GT(r.rpe.pairs, 0);
  EXPECT_LT(r.rpe.translation_pct, 1e-9);
  EXPECT_LT(r.rpe.rotation_deg_per_100m, 1e-6);
  EXPECT_EQ(r.steps, 23);
  EXPECT_LT(r.step_rmse_m, 1e-6);
  EXPECT_LT(r.step_rmse_deg, 1e-6);
  // The depth maps are the GT's own 1/256-m PNG values, written again: exact.
  EXPECT_EQ(r.abs_rel, 0.0);
  EXPECT_EQ(r.delta, 1.0);
  ASSERT_EQ(r.per_frame.size(), 24u);
  // Every GT point of a block's region is in the cloud (float32 at ~100 m); the few cloud points there
  // that only views outside the block's context saw are not in its GT, so Acc is small but not 0.
  std::printf("oracle drive: Acc %.5f m, Comp %.6f m over %lld blocks\n", r.acc, r.comp, static_cast<long long>(r.blocks));
  EXPECT_EQ(r.blocks, 3);
  EXPECT_LT(r.comp, 1e-4);
  EXPECT_LT(r.acc, 0.05);  // measured 0.008 m
  // Reports, with the picture.
  const auto files = write_drive_reports(dir / "eval", {r}, "oracle");
  EXPECT_EQ(files.size(), 5u);
  EXPECT_TRUE(std::filesystem::exists(dir / "eval" / ("topdown_" + scene->info().scene + ".png")));
  // Units follow the mode: metres for a metric stream, the stream's units ("u") for one that is not.
  const auto metric_md = test::read_bytes(dir / "eval" / "drive.md");
  EXPECT_NE(metric_md.find(" m | "), std::string::npos) << metric_md;
  auto aligned = r;
  aligned.metric = false;
  aligned.mode = "none";
  write_drive_reports(dir / "eval_aligned", {aligned}, "oracle");
  const auto aligned_md = test::read_bytes(dir / "eval_aligned" / "drive.md");
  const auto row = aligned_md.substr(aligned_md.find("| " + scene->info().scene));
  EXPECT_NE(row.find(" u | "), std::string::npos) << row;
  EXPECT_EQ(row.substr(0, row.find('\n')).find(" m | "), std::string::npos) << row;
  // A folder of drives gets a mean row (over the drives where a metric is finite).
  write_drive_reports(dir / "eval_two", {r, aligned}, "oracle");
  const auto two = test::read_bytes(dir / "eval_two" / "drive.md");
  EXPECT_NE(two.find("| **mean of 2** |"), std::string::npos) << two;
  EXPECT_EQ(test::read_bytes(dir / "eval" / "drive.md").find("mean of"), std::string::npos);
}

namespace {

// An oracle drive whose camera-0 poses in poses.jsonl are rewritten by `move(frame offset, pose)`
// (the pose a JSON 4×4), scored by evaluate_drive.
DriveResult moved_camera0(const test::ScratchDir& dir, const std::function<void(int64_t, nlohmann::json&)>& move) {
  const auto out = dir / "stream";
  const auto scene = oracle_stream(dir, out, 0);
  const auto camera0 = scene->info().cameras[0].name;
  std::istringstream lines(test::read_bytes(out / "poses.jsonl"));
  std::string moved;
  int64_t first = -1;
  for (std::string line; std::getline(lines, line);) {
    if (line.empty()) continue;
    auto j = nlohmann::json::parse(line);
    const int64_t f = j["frame"].get<int64_t>();
    if (first < 0) first = f;
    if (j["camera"] == camera0) move(f - first, j["world_from_cam"]);
    moved += j.dump() + "\n";
  }
  test::write_bytes(out / "poses.jsonl", moved);
  DriveEvalOptions o;
  o.voxel = 0;
  o.rpe_lengths = {20, 50};
  return evaluate_drive(*scene, out, o);
}

}  // namespace

// The step error (the σ of the fusion's model edges): camera 0 of every timestamp k moved by k · 0.1 m
// along the drive frame's x, so that each step between consecutive timestamps is 0.1 m off and no
// rotation is: the RMS is 0.1 m and 0°, exactly.
TEST(DriveEval, TheStepErrorIsTheRmsOfConsecutiveMotionErrors) {
  test::ScratchDir dir;
  const auto r = moved_camera0(dir, [](int64_t k, nlohmann::json& m) { m[0][3] = m[0][3].get<double>() + 0.1 * static_cast<double>(k); });
  EXPECT_EQ(r.steps, 23);
  EXPECT_NEAR(r.step_rmse_m, 0.1, 1e-6);
  EXPECT_LT(r.step_rmse_deg, 1e-6);
  write_drive_reports(dir / "eval", {r}, "moved");
  const auto j = nlohmann::json::parse(test::read_bytes(dir / "eval" / "results.json"));
  EXPECT_NEAR(j["drives"][0]["step_error"]["translation_rmse_m"].get<double>(), 0.1, 1e-6);
}

// The length calibration (trig_infer --model-length-factor): camera 0's positions scaled by 1.5 about
// the drive frame's origin make every step 1.5× its true length with its rotation exact, so the median
// ratio is 1.5 and the step error divided by it is 0, while the raw step error is half a step.
TEST(DriveEval, TheLengthFactorIsTheMedianStepRatioAndCalibratesTheStepError) {
  test::ScratchDir dir;
  const auto r = moved_camera0(dir, [](int64_t, nlohmann::json& m) {
    for (int k = 0; k < 3; ++k) m[k][3] = 1.5 * m[k][3].get<double>();
  });
  EXPECT_EQ(r.steps, 23);
  EXPECT_NEAR(r.step_length_factor, 1.5, 1e-6);
  EXPECT_LT(r.step_rmse_m_calibrated, 1e-6);
  EXPECT_GT(r.step_rmse_m, 0.1);
  write_drive_reports(dir / "eval", {r}, "stretched");
  const auto j = nlohmann::json::parse(test::read_bytes(dir / "eval" / "results.json"));
  EXPECT_NEAR(j["drives"][0]["step_error"]["length_factor"].get<double>(), 1.5, 1e-6);
  const auto csv = test::read_bytes(dir / "eval" / "drives.csv");
  EXPECT_NE(csv.find(",step_length_factor,step_rmse_m_calibrated\n"), std::string::npos) << csv;
}

// The grid that indexes the fused cloud once: a box query equals the brute-force box filter (cells
// straddling the box, negative coordinates, empty boxes), and touches only the cells of the box.
TEST(PointGrid, BoxQueriesEqualTheBruteForceFilter) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(3);
  const auto pts = (at::rand({20000, 3}, gen, at::kDouble) - 0.5) * 400;  // ±200 m
  const PointGrid grid(pts, 20.0);
  EXPECT_EQ(grid.size(), 20000);
  const auto p32 = pts.to(at::kFloat).to(at::kDouble);
  for (int q = 0; q < 20; ++q) {
    const auto centre = (at::rand({3}, gen, at::kDouble) - 0.5) * 400;
    const auto half = at::rand({3}, gen, at::kDouble) * 60;
    const auto lo = centre - half, hi = centre + half;
    const auto expected = p32.index({((p32 >= lo) & (p32 <= hi)).all(-1)});
    const auto got = grid.in_box(lo, hi);
    ASSERT_EQ(got.size(0), expected.size(0)) << q;
    if (got.size(0) == 0) continue;
    // Same set: compare sorted by a key.
    auto key = [](const at::Tensor& t) { return std::get<0>((t.select(1, 0) * 1e6 + t.select(1, 1) * 1e3 + t.select(1, 2)).sort()); };
    EXPECT_TRUE(at::allclose(key(got), key(expected), 0, 1e-6)) << q;
  }
  EXPECT_EQ(grid.in_box(at::full({3}, 500.0, at::kDouble), at::full({3}, 600.0, at::kDouble)).size(0), 0);
}

TEST(DriveEval, CorruptedStreamFilesAreErrorsNamingTheFile) {
  test::ScratchDir dir;
  const auto out = dir / "stream";
  const auto scene = oracle_stream(dir, out, 0.2);
  DriveEvalOptions o;
  const auto stats = test::read_bytes(out / "stream_stats.json");
  const auto poses = test::read_bytes(out / "poses.jsonl");
  const auto stats_file = (out / "stream_stats.json").string(), poses_file = (out / "poses.jsonl").string();
  auto restore = [&] {
    test::write_bytes(out / "stream_stats.json", stats);
    test::write_bytes(out / "poses.jsonl", poses);
  };
  EXPECT_NO_THROW(evaluate_drive(*scene, out, o));
  // stream_stats.json: truncated, not a stream's, a wrong type, a non-matrix.
  test::write_bytes(out / "stream_stats.json", stats.substr(0, stats.size() / 2));
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, stats_file, "");
  test::write_bytes(out / "stream_stats.json", "{\"format\": \"trig-predictions\"}");
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, stats_file, "format");
  auto j = nlohmann::json::parse(stats);
  j["metric"] = "yes";
  test::write_bytes(out / "stream_stats.json", j.dump());
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, stats_file, "wrong types");
  j = nlohmann::json::parse(stats);
  j["world_from_drive"] = {1, 2, 3};
  test::write_bytes(out / "stream_stats.json", j.dump());
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, stats_file, "world_from_drive");
  j = nlohmann::json::parse(stats);
  j["input_size"] = {56.5, 112};
  test::write_bytes(out / "stream_stats.json", j.dump());
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, stats_file, "input_size");
  j = nlohmann::json::parse(stats);
  j["cameras"] = {"CAM_00", "CAM_FRONT"};
  test::write_bytes(out / "stream_stats.json", j.dump());
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, stats_file, "CAM_FRONT");
  restore();
  // poses.jsonl: a truncated last line, a frame out of the scene, a float frame, a missing camera.
  test::write_bytes(out / "poses.jsonl", poses.substr(0, poses.size() - 40));
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, poses_file, "line 48");
  auto lines = poses.substr(0, poses.find('\n'));
  auto first = nlohmann::json::parse(lines);
  first["frame"] = 999;
  test::write_bytes(out / "poses.jsonl", first.dump() + "\n" + poses.substr(poses.find('\n') + 1));
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, poses_file, "frame 999");
  first["frame"] = 0.5;
  test::write_bytes(out / "poses.jsonl", first.dump() + "\n" + poses.substr(poses.find('\n') + 1));
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, poses_file, "frame");
  test::write_bytes(out / "poses.jsonl", poses.substr(poses.find('\n') + 1));  // frame 0 lacks camera 0
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, poses_file, "has 1 of 2 cameras");
  test::write_bytes(out / "poses.jsonl", "");
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, poses_file, "empty stream");
  restore();
  // The odometry fed in: one pose short of the stream, or not a TUM file.
  const auto odometry_file = out / ("odometry_" + scene->info().cameras[0].name + ".tum");
  ASSERT_TRUE(std::filesystem::exists(odometry_file));
  const auto odometry = test::read_bytes(odometry_file);
  test::write_bytes(odometry_file, odometry.substr(0, odometry.rfind('\n', odometry.size() - 2) + 1));
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, odometry_file.string(), "streamed timestamps");
  test::write_bytes(odometry_file, odometry + "1.0 x y z\n");
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, odometry_file.string(), "");
  test::write_bytes(odometry_file, odometry);
  // drive.ply cut short; a missing file.
  const auto ply = test::read_bytes(out / "drive.ply");
  test::write_bytes(out / "drive.ply", ply.substr(0, ply.size() - 7));
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, (out / "drive.ply").string(), "vertices");
  std::filesystem::remove(out / "poses.jsonl");
  test::expect_error([&] { evaluate_drive(*scene, out, o); }, poses_file, "");
}

}  // namespace trig::eval
