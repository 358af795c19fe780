#include "trig/eval/drive.h"

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>

#include "trig/core/error.h"
#include "trig/core/stats.h"
#include "trig/data/sampler.h"
#include "trig/eval/metrics.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/transform.h"
#include "trig/geometry/umeyama.h"
#include "trig/infer/drive_writer.h"
#include "trig/io/file.h"
#include "trig/io/geometry_files.h"
#include "trig/io/image.h"
#include "trig/io/json.h"
#include "trig/io/plot.h"

namespace trig::eval {
namespace fs = std::filesystem;
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// A cell's key: 21 bits per axis (cells of 1 m reach ±1,000 km), x major, then y, then z, so the
// cells of one (x, y) column are one contiguous run of keys.
constexpr int64_t kCellBits = 21, kCellOffset = int64_t{1} << (kCellBits - 1);
int64_t cell_key(int64_t x, int64_t y, int64_t z) {
  return ((x + kCellOffset) << (2 * kCellBits)) | ((y + kCellOffset) << kCellBits) | (z + kCellOffset);
}

double rmse(const at::Tensor& a, const at::Tensor& b) { return (a - b).square().sum(-1).mean().sqrt().item<double>(); }

// The angle of R: KITTI devkit's rotationError is acos((tr R − 1) / 2); the same angle from atan2 of the
// sine and cosine parts keeps its precision near 0, where acos loses half the digits.
double rotation_angle_rad(const Eigen::Matrix3d& r) {
  const Eigen::Vector3d v(r(2, 1) - r(1, 2), r(0, 2) - r(2, 0), r(1, 0) - r(0, 1));
  return std::atan2(0.5 * v.norm(), 0.5 * (r.trace() - 1.0));
}

at::Tensor centres(const std::vector<Eigen::Matrix4d>& world_from_cam) {
  auto out = at::empty({static_cast<int64_t>(world_from_cam.size()), 3}, at::kDouble);
  for (size_t i = 0; i < world_from_cam.size(); ++i)
    for (int k = 0; k < 3; ++k) out[i][k] = world_from_cam[i](k, 3);
  return out;
}

}  // namespace

PointGrid::PointGrid(const at::Tensor& points, double cell) : cell_(cell) {
  TRIG_CHECK(cell > 0, "", "PointGrid", "cell must be > 0, got ", cell);
  const auto p = points.to(at::kFloat).reshape({-1, 3}).contiguous();
  const auto cells = (p.to(at::kDouble) / cell).floor().clamp(-kCellOffset, kCellOffset - 1).to(at::kLong).contiguous();
  const int64_t n = p.size(0);
  const int64_t* c = cells.data_ptr<int64_t>();
  std::vector<std::pair<int64_t, int64_t>> order(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) order[i] = {cell_key(c[3 * i], c[3 * i + 1], c[3 * i + 2]), i};
  std::sort(order.begin(), order.end());
  std::vector<int64_t> index(static_cast<size_t>(n));
  keys_.resize(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) keys_[i] = order[i].first, index[i] = order[i].second;
  points_ = n > 0 ? p.index_select(0, at::tensor(index, at::kLong)) : p;
}

at::Tensor PointGrid::in_box(const at::Tensor& lo, const at::Tensor& hi) const {
  const auto l = lo.to(at::kDouble).contiguous(), h = hi.to(at::kDouble).contiguous();
  int64_t a[3], b[3];
  for (int k = 0; k < 3; ++k) {
    a[k] = std::max(-kCellOffset, static_cast<int64_t>(std::floor(l[k].item<double>() / cell_)));
    b[k] = std::min(kCellOffset - 1, static_cast<int64_t>(std::floor(h[k].item<double>() / cell_)));
  }
  std::vector<at::Tensor> parts;
  for (int64_t x = a[0]; x <= b[0]; ++x)
    for (int64_t y = a[1]; y <= b[1]; ++y) {
      const auto first = std::lower_bound(keys_.begin(), keys_.end(), cell_key(x, y, a[2]));
      const auto last = std::upper_bound(first, keys_.end(), cell_key(x, y, b[2]));
      if (last > first) parts.push_back(points_.narrow(0, first - keys_.begin(), last - first));
    }
  if (parts.empty()) return at::zeros({0, 3}, at::kDouble);
  const auto p = at::cat(parts).to(at::kDouble);
  return p.index({((p >= l) & (p <= h)).all(-1)});
}

void DriveEvalOptions::check() const {
  TRIG_CHECK(!rpe_lengths.empty(), "", "rpe_lengths", "must not be empty");
  for (double l : rpe_lengths) TRIG_CHECK(l > 0 && std::isfinite(l), "", "rpe_lengths", "must be > 0 metres, got ", l);
  TRIG_CHECK(rpe_step >= 1, "", "rpe_step", "must be >= 1, got ", rpe_step);
  TRIG_CHECK(block_frames >= 1, "", "block_frames", "must be >= 1, got ", block_frames);
  TRIG_CHECK(voxel >= 0, "", "voxel", "must be >= 0, got ", voxel);
  TRIG_CHECK(crop_radius > 0, "", "crop_radius", "must be > 0 metres, got ", crop_radius);
  TRIG_CHECK(context_frames >= 0, "", "context_frames", "must be >= 0, got ", context_frames);
  TRIG_CHECK(min_depth >= 0 && max_depth > min_depth, "", "max_depth", "need 0 <= min_depth < max_depth, got ", min_depth,
             " and ", max_depth);
}

AteResult absolute_trajectory_error(const at::Tensor& pred_centres, const at::Tensor& gt_centres) {
  TRIG_CHECK(pred_centres.dim() == 2 && pred_centres.size(1) == 3 && pred_centres.sizes() == gt_centres.sizes(), "", "ate",
             "expected predicted and GT centres [N,3] of one shape, got ", pred_centres.sizes(), " and ", gt_centres.sizes());
  const auto p = pred_centres.to(at::kDouble), g = gt_centres.to(at::kDouble);
  AteResult r;
  r.poses = p.size(0);
  if (r.poses == 0) {
    r.unaligned = r.se3 = r.sim3 = r.sim3_scale = kNaN;
    return r;
  }
  r.unaligned = rmse(p, g);
  r.se3 = r.sim3 = r.sim3_scale = kNaN;
  try {
    r.se3 = rmse(geometry::umeyama_alignment(p, g, {}, false).apply(p), g);
    const auto s = geometry::umeyama_alignment(p, g, {}, true);
    r.sim3 = rmse(s.apply(p), g);
    r.sim3_scale = s.scale;
    r.sim3_rigid = geometry::to_matrix4d(geometry::make_transform(s.rotation, s.translation));
  } catch (const c10::Error&) {
    // fewer than 3 poses or all at one point: the aligned forms stay NaN
  }
  return r;
}

RpeResult relative_pose_error(const std::vector<Eigen::Matrix4d>& pred, const std::vector<Eigen::Matrix4d>& gt,
                              const std::vector<double>& lengths, int64_t step) {
  TRIG_CHECK(pred.size() == gt.size(), "", "rpe", "expected as many predicted as GT poses, got ", pred.size(), " and ",
             gt.size());
  TRIG_CHECK(step >= 1, "", "rpe_step", "must be >= 1");
  const size_t n = gt.size();
  std::vector<double> dist(n, 0.0);  // GT path length from the first pose
  for (size_t i = 1; i < n; ++i) dist[i] = dist[i - 1] + (gt[i].topRightCorner<3, 1>() - gt[i - 1].topRightCorner<3, 1>()).norm();
  RpeResult out;
  double t_sum = 0, r_sum = 0;
  for (double len : lengths) {
    double tl = 0, rl = 0;
    int64_t count = 0;
    for (size_t i = 0; i < n; i += static_cast<size_t>(step)) {
      size_t j = i;
      while (j < n && dist[j] <= dist[i] + len) ++j;
      if (j >= n) break;  // the later first frames do not reach ℓ either
      const Eigen::Matrix4d dg = geometry::invert_rigid(gt[i]) * gt[j];
      const Eigen::Matrix4d dp = geometry::invert_rigid(pred[i]) * pred[j];
      const Eigen::Matrix4d e = geometry::invert_rigid(dp) * dg;
      tl += e.topRightCorner<3, 1>().norm() / len;
      rl += rotation_angle_rad(e.topLeftCorner<3, 3>()) / len;
      ++count;
    }
    if (count > 0) out.per_length[len] = {100.0 * tl / count, 100.0 * rl / count * 180.0 / M_PI};
    t_sum += tl;
    r_sum += rl;
    out.pairs += count;
  }
  out.translation_pct = out.pairs ? 100.0 * t_sum / out.pairs : kNaN;
  out.rotation_deg_per_100m = out.pairs ? 100.0 * r_sum / out.pairs * 180.0 / M_PI : kNaN;
  return out;
}

namespace {

// What stream_stats.json says of a streamed drive: the prior mode, the units, the drive frame, the
// streamed cameras (scene indices, camera 0 first) and the model input size.
struct StreamRun {
  std::string mode;
  bool metric = false;
  Eigen::Matrix4d drive_from_world = Eigen::Matrix4d::Identity();
  std::map<std::string, double> stats;  // timestamps_per_s, peak_rss_mb, seconds, seam means
  std::vector<int64_t> cameras;
  std::map<std::string, int64_t> camera_index;  // scene camera name -> index
  int64_t height = 0, width = 0;
};

StreamRun read_stream_run(const data::SceneInfo& info, const fs::path& stream_dir) {
  StreamRun run;
  const auto stats_file = (stream_dir / "stream_stats.json").string();
  const auto stats = io::parse_json(io::read_file(stats_file), stats_file);
  TRIG_CHECK(stats.is_object() && stats.value("format", "") == "trig-stream", stats_file, "format",
             "not a trig_infer --stream statistics file");
  for (const char* key : {"mode", "metric", "world_from_drive", "cameras"})
    TRIG_CHECK(stats.contains(key), stats_file, key, "missing");
  TRIG_CHECK(stats["mode"].is_string() && stats["metric"].is_boolean() && stats["cameras"].is_array(), stats_file, "mode",
             "wrong types for mode / metric / cameras");
  run.mode = stats["mode"].get<std::string>();
  run.metric = stats["metric"].get<bool>();
  run.drive_from_world =
      geometry::invert_rigid(io::json_matrix(stats["world_from_drive"], 4, 4, stats_file, "world_from_drive"));
  for (const char* key : {"timestamps_per_s", "peak_rss_mb", "seconds"})
    if (stats.contains(key) && stats[key].is_number()) run.stats[key] = stats[key].get<double>();
  if (stats.contains("seam_mean") && stats["seam_mean"].is_object())
    for (const auto& [k, v] : stats["seam_mean"].items())
      if (v.is_number()) run.stats["seam_" + k] = v.get<double>();
  for (size_t c = 0; c < info.cameras.size(); ++c) run.camera_index[info.cameras[c].name] = static_cast<int64_t>(c);
  for (const auto& c : stats["cameras"]) {
    TRIG_CHECK(c.is_string() && run.camera_index.count(c.get<std::string>()), stats_file, "cameras", "camera ", c.dump(),
               " is not in scene ", info.scene);
    run.cameras.push_back(run.camera_index.at(c.get<std::string>()));
  }
  TRIG_CHECK(!run.cameras.empty(), stats_file, "cameras", "empty");
  TRIG_CHECK(stats.contains("input_size") && stats["input_size"].is_array() && stats["input_size"].size() == 2, stats_file,
             "input_size", "missing or not [height, width]");
  run.height = io::json_integer(stats["input_size"][0], stats_file, "input_size");
  run.width = io::json_integer(stats["input_size"][1], stats_file, "input_size");
  TRIG_CHECK(run.height > 0 && run.width > 0 && run.height <= 16384 && run.width <= 16384, stats_file, "input_size",
             "out of range: ", run.height, "x", run.width);
  return run;
}

// poses.jsonl: frame -> camera -> world_from_cam (drive frame, output units), every frame complete.
std::map<int64_t, std::map<int64_t, Eigen::Matrix4d>> read_stream_poses(const data::SceneInfo& info, const fs::path& stream_dir,
                                                                          const StreamRun& run) {
  const auto poses_file = (stream_dir / "poses.jsonl").string();
  std::istringstream lines(io::read_file(poses_file));
  std::map<int64_t, std::map<int64_t, Eigen::Matrix4d>> pred;
  size_t lineno = 0;
  for (std::string line; std::getline(lines, line);) {
    ++lineno;
    if (line.empty()) continue;
    const std::string where = "line " + std::to_string(lineno);
    nlohmann::json j;
    try {
      j = io::parse_json(line, poses_file);
    } catch (const Error& e) {
      throw Error(poses_file, where, e.reason());
    }
    TRIG_CHECK(j.is_object() && j.contains("frame") && j.contains("camera") && j.contains("world_from_cam"), poses_file,
               where, "expected {frame, camera, world_from_cam, ...}");
    const int64_t f = io::json_integer(j["frame"], poses_file, where + ": frame");
    TRIG_CHECK(f >= 0 && f < static_cast<int64_t>(info.frames.size()), poses_file, where, "frame ", f, " is not in scene ",
               info.scene);
    TRIG_CHECK(j["camera"].is_string() && run.camera_index.count(j["camera"].get<std::string>()), poses_file, where,
               "unknown camera");
    pred[f][run.camera_index.at(j["camera"].get<std::string>())] = io::json_matrix(j["world_from_cam"], 4, 4, poses_file, where);
  }
  TRIG_CHECK(!pred.empty(), poses_file, "poses", "no pose (an empty stream)");
  for (const auto& [f, by_cam] : pred)
    TRIG_CHECK(by_cam.size() == run.cameras.size(), poses_file, "frame " + std::to_string(f), "has ", by_cam.size(), " of ",
               run.cameras.size(), " cameras");
  return pred;
}

// The similarity that takes the output into GT units and the drive frame: the identity for a metric
// stream, the ATE's Sim(3) fit otherwise.
struct OutputAlignment {
  Eigen::Matrix4d rigid = Eigen::Matrix4d::Identity();
  double scale = 1.0;
  bool identity() const { return scale == 1.0 && rigid.isIdentity(); }
  Eigen::Matrix4d apply(const Eigen::Matrix4d& w) const {
    Eigen::Matrix4d m = w;
    m.topRightCorner<3, 1>() *= scale;
    return rigid * m;
  }
};

// ATE over every view, RPE over camera 0 (after the alignment), the tracks for the picture. Returns
// the alignment.
OutputAlignment score_trajectory(const data::SceneInfo& info, const StreamRun& run,
                                 const std::map<int64_t, std::map<int64_t, Eigen::Matrix4d>>& pred,
                                 const DriveEvalOptions& options, DriveResult& r, std::vector<Eigen::Matrix4d>& g_cam0) {
  std::vector<Eigen::Matrix4d> p_all, g_all, p_cam0;
  for (const auto& [f, by_cam] : pred) {
    for (const auto& [c, w] : by_cam) {
      const Eigen::Matrix4d gt = run.drive_from_world * data::world_from_cam(info, f, c);
      p_all.push_back(w);
      g_all.push_back(gt);
      if (c == run.cameras[0]) {
        p_cam0.push_back(w);
        g_cam0.push_back(gt);
      }
    }
  }
  r.frames = static_cast<int64_t>(pred.size());
  r.views = static_cast<int64_t>(p_all.size());
  r.ate = absolute_trajectory_error(centres(p_all), centres(g_all));
  // A stream that is not metric is scored after its Sim(3) (the ATE's own fit): the poses'
  // translations and all lengths scaled.
  OutputAlignment align;
  if (!run.metric && std::isfinite(r.ate.sim3_scale)) {
    align.scale = r.ate.sim3_scale;
    align.rigid = r.ate.sim3_rigid;
  }
  std::vector<Eigen::Matrix4d> p_rpe;
  for (const auto& w : p_cam0) p_rpe.push_back(align.apply(w));
  r.rpe = relative_pose_error(p_rpe, g_cam0, options.rpe_lengths, options.rpe_step);
  std::vector<Eigen::Matrix4d> pred_steps, gt_steps;
  std::vector<double> ratios;
  for (size_t i = 1; i < p_rpe.size(); ++i) {
    pred_steps.push_back(geometry::invert_rigid(p_rpe[i - 1]) * p_rpe[i]);
    gt_steps.push_back(geometry::invert_rigid(g_cam0[i - 1]) * g_cam0[i]);
    const double truth = gt_steps.back().topRightCorner<3, 1>().norm();
    if (truth >= 0.01) ratios.push_back(pred_steps.back().topRightCorner<3, 1>().norm() / truth);
  }
  // RMS of the consecutive motion errors, the predicted translation divided by `factor`.
  auto step_rms = [&](double factor, double* rmse_deg) {
    double t2 = 0, r2 = 0;
    for (size_t i = 0; i < pred_steps.size(); ++i) {
      Eigen::Matrix4d p = pred_steps[i];
      p.topRightCorner<3, 1>() /= factor;
      const Eigen::Matrix4d e = geometry::invert_rigid(p) * gt_steps[i];
      t2 += e.topRightCorner<3, 1>().squaredNorm();
      r2 += std::pow(rotation_angle_rad(e.topLeftCorner<3, 3>()) * 180.0 / M_PI, 2);
    }
    if (rmse_deg) *rmse_deg = std::sqrt(r2 / static_cast<double>(pred_steps.size()));
    return std::sqrt(t2 / static_cast<double>(pred_steps.size()));
  };
  r.steps = static_cast<int64_t>(pred_steps.size());
  r.step_rmse_m = r.steps ? step_rms(1.0, &r.step_rmse_deg) : kNaN;
  if (!r.steps) r.step_rmse_deg = kNaN;
  r.step_length_factor = ratios.empty() ? kNaN : quantile_of(at::tensor(ratios, at::kDouble), 0.5);
  r.step_rmse_m_calibrated = r.steps && std::isfinite(r.step_length_factor) && r.step_length_factor > 0
                                 ? step_rms(r.step_length_factor, nullptr)
                                 : kNaN;
  r.pred_track = centres(p_rpe);
  r.gt_track = centres(g_cam0);
  return align;
}

// The odometry that was fed in (odometry_<CAM0>.tum), scored on the same frames as the output.
void score_odometry(const data::SceneInfo& info, const fs::path& stream_dir, const StreamRun& run,
                    const std::vector<Eigen::Matrix4d>& g_cam0, const DriveEvalOptions& options, DriveResult& r) {
  const auto odometry_file = stream_dir / ("odometry_" + info.cameras[run.cameras[0]].name + ".tum");
  if (!fs::exists(odometry_file)) return;
  const auto odo = io::read_tum_trajectory(odometry_file);
  TRIG_CHECK(odo.size() == g_cam0.size(), odometry_file.string(), "poses", "holds ", odo.size(), " poses for ",
             g_cam0.size(), " streamed timestamps");
  std::vector<Eigen::Matrix4d> p_odo;
  for (const auto& tp : odo) p_odo.push_back(tp.world_from_cam);
  r.has_odometry = true;
  r.odometry_ate = absolute_trajectory_error(centres(p_odo), centres(g_cam0));
  r.odometry_rpe = relative_pose_error(p_odo, g_cam0, options.rpe_lengths, options.rpe_step);
  r.odometry_track = centres(p_odo);
}

// Per timestamp: the depth maps against the ground truth, and the GT points of its views
// (voxel-down-sampled, kept while a block may need them); per block of timestamps: Acc/Comp of the
// fused cloud near the block's camera-0 track.
void score_depth_and_cloud(const data::Scene& scene, const fs::path& stream_dir, const StreamRun& run,
                           const std::vector<int64_t>& frames, const at::Tensor& cam0_centres, const OutputAlignment& align,
                           const DriveEvalOptions& options, DriveResult& r) {
  const auto& info = scene.info();
  auto cloud = io::read_ply(stream_dir / "drive.ply").points;
  if (!align.identity())
    cloud = geometry::transform_points(geometry::to_tensor(align.rigid), cloud.to(at::kDouble) * align.scale).to(at::kFloat);
  const PointGrid cloud_grid(cloud, std::max(options.crop_radius, 1.0));
  data::ResizeOptions resize;
  resize.height = run.height;
  resize.width = run.width;
  const bool have_maps = fs::is_directory(stream_dir / "depth");
  double abs_rel = 0, delta = 0, acc = 0, comp = 0;
  int64_t depth_frames = 0;
  std::map<int64_t, at::Tensor> gt_points;  // index into `frames` -> [M,3] drive frame, GT units
  const int64_t nf = static_cast<int64_t>(frames.size()), bsize = options.block_frames, ctx = options.context_frames;
  auto close_block = [&](int64_t k) {
    const int64_t b0 = k * bsize, b1 = std::min(nf, b0 + bsize);
    std::vector<at::Tensor> parts;
    for (auto it = gt_points.lower_bound(b0 - ctx); it != gt_points.end() && it->first < b1 + ctx; ++it) parts.push_back(it->second);
    if (parts.empty()) return;
    auto gt = at::cat(parts);
    if (options.voxel > 0 && gt.size(0) > 0) gt = gt.index_select(0, geometry::voxel_downsample_indices(gt, options.voxel));
    // The region: within crop_radius of the block's camera-0 track (a box first, then the distance).
    const auto track = cam0_centres.narrow(0, b0, b1 - b0);
    const auto lo = std::get<0>(track.min(0)) - options.crop_radius, hi = std::get<0>(track.max(0)) + options.crop_radius;
    auto near_track = [&](const at::Tensor& p) {
      if (p.size(0) == 0) return p;
      return p.index({nearest_distances(p, track, static_cast<int>(options.threads)) <= options.crop_radius});
    };
    const auto gt_box = gt.index({((gt >= lo) & (gt <= hi)).all(-1)});
    const auto ac = accuracy_completeness(near_track(cloud_grid.in_box(lo, hi)), near_track(gt_box), static_cast<int>(options.threads));
    if (std::isfinite(ac.accuracy) && std::isfinite(ac.completeness)) {
      acc += ac.accuracy;
      comp += ac.completeness;
      ++r.blocks;
    }
  };
  int64_t next_block = 0;
  for (int64_t i = 0; i < nf; ++i) {
    const int64_t f = frames[i];
    std::vector<at::Tensor> pd, gd, pts_frame;
    data::ClipRef ref;
    ref.frames = {f};
    ref.cameras = run.cameras;
    const auto gt = data::load_clip(scene, ref, resize);
    for (size_t ci = 0; ci < run.cameras.size(); ++ci) {
      const int64_t c = run.cameras[ci];
      const auto gt_depth = gt.depth[0][ci].to(at::kDouble);
      const auto valid = (gt_depth >= options.min_depth) & (gt_depth <= options.max_depth);
      if (have_maps) {
        const auto file = stream_dir / "depth" / info.cameras[c].name / io::frame_file(f, ".png");
        const auto depth_pred = io::read_depth_png(file).to(at::kDouble) * align.scale;
        TRIG_CHECK(depth_pred.size(0) == run.height && depth_pred.size(1) == run.width, file.string(), "size", "is ",
                   depth_pred.size(1), "x", depth_pred.size(0), ", the stream's input ", run.width, "x", run.height);
        pd.push_back(depth_pred.masked_select(valid & (depth_pred > 0)));
        gd.push_back(gt_depth.masked_select(valid & (depth_pred > 0)));
      }
      const Eigen::Matrix4d drive_from_cam = run.drive_from_world * data::world_from_cam(info, f, c);
      const auto pts = geometry::points_in_ref_from_depth(gt_depth, gt.intrinsics[0][ci], geometry::to_tensor(drive_from_cam));
      pts_frame.push_back(pts.index({valid}).reshape({-1, 3}));
    }
    auto frame_gt = at::cat(pts_frame);
    if (options.voxel > 0 && frame_gt.size(0) > 0)
      frame_gt = frame_gt.index_select(0, geometry::voxel_downsample_indices(frame_gt, options.voxel));
    gt_points[i] = frame_gt;
    if (!pd.empty()) {
      const auto m = depth_metrics(at::cat(pd), at::cat(gd));
      if (m.count > 0) {
        r.per_frame.push_back({f, m.abs_rel, m.delta, m.count});
        abs_rel += m.abs_rel;
        delta += m.delta;
        ++depth_frames;
      }
    }
    // Close every block whose context is complete; forget GT frames no later block reads.
    while (next_block * bsize < nf && (i + 1 >= std::min(nf, (next_block + 1) * bsize + ctx))) {
      close_block(next_block++);
      for (auto it = gt_points.begin(); it != gt_points.end() && it->first < next_block * bsize - ctx;) it = gt_points.erase(it);
    }
  }
  r.abs_rel = depth_frames ? abs_rel / depth_frames : kNaN;
  r.delta = depth_frames ? delta / depth_frames : kNaN;
  r.acc = r.blocks ? acc / r.blocks : kNaN;
  r.comp = r.blocks ? comp / r.blocks : kNaN;
  // A sample of the cloud for the picture.
  const int64_t keep = 200000;
  r.cloud = (cloud.size(0) > keep ? cloud.index_select(0, at::linspace(0, cloud.size(0) - 1, keep).to(at::kLong)) : cloud)
                .to(at::kDouble);
}

}  // namespace

DriveResult evaluate_drive(const data::Scene& scene, const fs::path& stream_dir, const DriveEvalOptions& options) {
  options.check();
  const auto& info = scene.info();
  DriveResult r;
  r.scene = info.scene;
  const StreamRun run = read_stream_run(info, stream_dir);
  r.mode = run.mode;
  r.metric = run.metric;
  r.stream = run.stats;
  const auto pred = read_stream_poses(info, stream_dir, run);
  std::vector<int64_t> frames;
  for (const auto& entry : pred) frames.push_back(entry.first);
  std::vector<Eigen::Matrix4d> g_cam0;
  const auto align = score_trajectory(info, run, pred, options, r, g_cam0);
  score_odometry(info, stream_dir, run, g_cam0, options, r);
  score_depth_and_cloud(scene, stream_dir, run, frames, centres(g_cam0), align, options, r);
  return r;
}

void plot_topdown(const fs::path& file, const DriveResult& r) {
  io::PlotCanvas canvas;
  canvas.image = cv::Mat(800, 800, CV_8UC3, cv::Scalar(255, 255, 255));
  auto all = at::cat({r.gt_track, r.pred_track});
  if (r.odometry_track.defined()) all = at::cat({all, r.odometry_track});
  if (r.cloud.defined() && r.cloud.size(0) > 0) all = at::cat({all, r.cloud});
  const auto finite = all.isfinite().all(-1);
  all = all.index({finite});
  TRIG_CHECK(all.size(0) > 0, file.string(), "topdown", "nothing to draw");
  // x right, z forward: a map seen from above with forward up.
  const double x0 = all.select(1, 0).min().item<double>(), x1 = all.select(1, 0).max().item<double>();
  const double z0 = all.select(1, 2).min().item<double>(), z1 = all.select(1, 2).max().item<double>();
  const double half = 0.5 * std::max({x1 - x0, z1 - z0, 1.0}) * 1.05, cx = 0.5 * (x0 + x1), cz = 0.5 * (z0 + z1);
  canvas.x0 = cx - half;
  canvas.x1 = cx + half;
  canvas.y0 = cz - half;
  canvas.y1 = cz + half;
  canvas.axes("top-down: " + r.scene + " (" + r.mode + ")", "x (m)", "z (m)", 4, 4);
  if (r.cloud.defined()) {
    const auto c = r.cloud.contiguous();
    const double* p = c.data_ptr<double>();
    for (int64_t i = 0; i < c.size(0); ++i)
      if (std::isfinite(p[3 * i]) && std::isfinite(p[3 * i + 2]))
        cv::circle(canvas.image, {canvas.px(p[3 * i]), canvas.py(p[3 * i + 2])}, 0, cv::Scalar(170, 170, 170), -1);
  }
  auto track = [&](const at::Tensor& t, const cv::Scalar& colour) {
    const auto c = t.contiguous();
    const double* p = c.data_ptr<double>();
    for (int64_t i = 1; i < c.size(0); ++i)
      cv::line(canvas.image, {canvas.px(p[3 * (i - 1)]), canvas.py(p[3 * (i - 1) + 2])},
               {canvas.px(p[3 * i]), canvas.py(p[3 * i + 2])}, colour, 2, cv::LINE_AA);
  };
  track(r.gt_track, cv::Scalar(40, 160, 40));
  if (r.odometry_track.defined()) track(r.odometry_track, cv::Scalar(0, 150, 240));  // orange (BGR)
  track(r.pred_track, cv::Scalar(40, 40, 220));
  const int legend_x = canvas.image.cols - canvas.right - 150;  // top right, clear of the axis titles
  cv::putText(canvas.image, "ground truth", {legend_x, canvas.top + 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(40, 160, 40), 1,
              cv::LINE_AA);
  cv::putText(canvas.image, "predicted", {legend_x, canvas.top + 40}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(40, 40, 220), 1,
              cv::LINE_AA);
  cv::putText(canvas.image, "fused cloud", {legend_x, canvas.top + 60}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(150, 150, 150), 1,
              cv::LINE_AA);
  if (r.odometry_track.defined())
    cv::putText(canvas.image, "odometry fed in", {legend_x, canvas.top + 80}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 150, 240), 1,
                cv::LINE_AA);
  io::write_png(file, canvas.image);
}

std::vector<fs::path> write_drive_reports(const fs::path& out, const std::vector<DriveResult>& results,
                                          const std::string& method) {
  fs::create_directories(out);
  std::vector<fs::path> files;
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  nlohmann::json all = nlohmann::json::array();
  std::string csv =
      "scene,mode,metric,frames,ate,ate_se3,ate_sim3,sim3_scale,rpe_t_pct,rpe_r_deg_100m,step_rmse_m,step_rmse_deg,abs_rel,delta_1.25,acc,comp,step_length_factor,step_rmse_m_calibrated\n";
  std::string md = "# Drive evaluation: " + method + "\n\n"
                   "| scene | mode | frames | ATE | ATE SE(3) | ATE Sim(3) (m) | RPE t (%) | RPE r (°/100 m) | Abs Rel | δ<1.25 | Acc (m) | Comp (m) "
                   "| odometry fed in: ATE cam 0 (m) | RPE t (%) | RPE r (°/100 m) |\n"
                   "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& r : results) {
    nlohmann::json per_length = nlohmann::json::object();
    for (const auto& [l, v] : r.rpe.per_length)
      per_length[io::format_fixed(l, 0)] = {{"translation_pct", v.first}, {"rotation_deg_per_100m", v.second}};
    nlohmann::json stream = nlohmann::json::object();
    for (const auto& [k, v] : r.stream) stream[k] = num(v);
    all.push_back({{"scene", r.scene},
                   {"mode", r.mode},
                   {"metric", r.metric},
                   {"frames", r.frames},
                   {"views", r.views},
                   {"ate", {{"unaligned", num(r.ate.unaligned)}, {"se3", num(r.ate.se3)}, {"sim3", num(r.ate.sim3)}, {"sim3_scale", num(r.ate.sim3_scale)}}},
                   {"rpe", {{"translation_pct", num(r.rpe.translation_pct)}, {"rotation_deg_per_100m", num(r.rpe.rotation_deg_per_100m)}, {"pairs", r.rpe.pairs}, {"per_length", per_length}}},
                   {"step_error", {{"translation_rmse_m", num(r.step_rmse_m)}, {"rotation_rmse_deg", num(r.step_rmse_deg)}, {"steps", r.steps},
                                   {"length_factor", num(r.step_length_factor)},
                                   {"translation_rmse_m_calibrated", num(r.step_rmse_m_calibrated)},
                                   {"note", "camera 0's motion between consecutive timestamps against the truth: with the rig only, "
                                            "length_factor is the calibration of --model-length-factor (the median of predicted over "
                                            "true step lengths) and the calibrated RMS with rotation_rmse_deg the sigma of "
                                            "--model-motion-sigma"}}},
                   {"abs_rel", num(r.abs_rel)},
                   {"delta_1.25", num(r.delta)},
                   {"acc", num(r.acc)},
                   {"comp", num(r.comp)},
                   {"blocks", r.blocks},
                   {"stream", stream}});
    if (r.has_odometry)
      all.back()["odometry"] = {{"ate_cam0", {{"unaligned", num(r.odometry_ate.unaligned)}, {"se3", num(r.odometry_ate.se3)}}},
                                {"rpe", {{"translation_pct", num(r.odometry_rpe.translation_pct)},
                                         {"rotation_deg_per_100m", num(r.odometry_rpe.rotation_deg_per_100m)}}},
                                {"note", "the odometry fed in, scored as the output on camera 0"}};
    auto f = [](double v, int d) { return io::format_fixed(v, d); };
    csv += r.scene + "," + r.mode + "," + (r.metric ? "true" : "false") + "," + std::to_string(r.frames) + "," + f(r.ate.unaligned, 4) +
           "," + f(r.ate.se3, 4) + "," + f(r.ate.sim3, 4) + "," + f(r.ate.sim3_scale, 4) + "," + f(r.rpe.translation_pct, 3) + "," +
           f(r.rpe.rotation_deg_per_100m, 3) + "," + f(r.step_rmse_m, 4) + "," + f(r.step_rmse_deg, 4) + "," + f(r.abs_rel, 4) + "," + f(r.delta, 4) + "," + f(r.acc, 3) + "," + f(r.comp, 3) + "," + f(r.step_length_factor, 4) + "," + f(r.step_rmse_m_calibrated, 4) + "\n";
    // Unaligned and SE(3)-aligned errors are in the stream's own units: metres only for a metric stream.
    const std::string unit = r.metric ? " m" : " u";
    md += "| " + r.scene + " | " + r.mode + " | " + std::to_string(r.frames) + " | " + f(r.ate.unaligned, 3) + unit + " | " + f(r.ate.se3, 3) + unit +
          " | " + f(r.ate.sim3, 3) + " | " + f(r.rpe.translation_pct, 2) + " | " + f(r.rpe.rotation_deg_per_100m, 2) + " | " +
          f(r.abs_rel, 3) + " | " + f(100 * r.delta, 1) + " % | " + f(r.acc, 2) + " | " + f(r.comp, 2) + " | " +
          (r.has_odometry ? f(r.odometry_ate.unaligned, 3) + " | " + f(r.odometry_rpe.translation_pct, 2) + " | " +
                                f(r.odometry_rpe.rotation_deg_per_100m, 2)
                          : std::string("— | — | —")) +
          " |\n";
    std::string frames_csv = "frame,abs_rel,delta_1.25,pixels\n";
    for (const auto& pf : r.per_frame)
      frames_csv += std::to_string(pf.frame) + "," + f(pf.abs_rel, 5) + "," + f(pf.delta, 5) + "," + std::to_string(pf.pixels) + "\n";
    const auto ff = out / ("frames_" + r.scene + ".csv");
    io::write_file_atomic(ff, frames_csv);
    files.push_back(ff);
    const auto png = out / ("topdown_" + r.scene + ".png");
    plot_topdown(png, r);
    files.push_back(png);
  }
  // A folder of drives (a data-set run): the mean over them, each metric over the drives where it is finite.
  if (results.size() > 1) {
    auto mean = [&](const std::function<double(const DriveResult&)>& get) {
      double sum = 0;
      int64_t n = 0;
      for (const auto& r : results)
        if (std::isfinite(get(r))) sum += get(r), ++n;
      return n ? sum / static_cast<double>(n) : kNaN;
    };
    auto f = [](double v, int d) { return io::format_fixed(v, d); };
    int64_t frames = 0;
    for (const auto& r : results) frames += r.frames;
    md += "| **mean of " + std::to_string(results.size()) + "** | | " + std::to_string(frames) + " | " +
          f(mean([](const DriveResult& r) { return r.ate.unaligned; }), 3) + " | " +
          f(mean([](const DriveResult& r) { return r.ate.se3; }), 3) + " | " + f(mean([](const DriveResult& r) { return r.ate.sim3; }), 3) +
          " | " + f(mean([](const DriveResult& r) { return r.rpe.translation_pct; }), 2) + " | " +
          f(mean([](const DriveResult& r) { return r.rpe.rotation_deg_per_100m; }), 2) + " | " +
          f(mean([](const DriveResult& r) { return r.abs_rel; }), 3) + " | " + f(100 * mean([](const DriveResult& r) { return r.delta; }), 1) +
          " % | " + f(mean([](const DriveResult& r) { return r.acc; }), 2) + " | " + f(mean([](const DriveResult& r) { return r.comp; }), 2) +
          " | " + f(mean([](const DriveResult& r) { return r.has_odometry ? r.odometry_ate.unaligned : kNaN; }), 3) + " | " +
          f(mean([](const DriveResult& r) { return r.has_odometry ? r.odometry_rpe.translation_pct : kNaN; }), 2) + " | " +
          f(mean([](const DriveResult& r) { return r.has_odometry ? r.odometry_rpe.rotation_deg_per_100m : kNaN; }), 2) + " |\n";
  }
  md += "\nATE over every view's camera centre; RPE (KITTI) on the first camera; Abs Rel / δ per timestamp; "
        "Acc/Comp of drive.ply per block of timestamps. A stream that is not metric is scored after its Sim(3). "
        "Units: m, metres; u, the normalised units of a stream that is not metric (its unaligned and SE(3) ATE). "
        "The odometry columns score the ego poses the stream was fed (prior and fused modes): with the scene's own "
        "poses fed unchanged they are 0, and the output's pose errors are echoes of that input.\n";
  for (const auto& [name, text] : std::vector<std::pair<std::string, std::string>>{
           {"results.json", nlohmann::json{{"method", method}, {"drives", all}}.dump(1) + "\n"}, {"drives.csv", csv}, {"drive.md", md}}) {
    io::write_file_atomic(out / name, text);
    files.push_back(out / name);
  }
  return files;
}

}  // namespace trig::eval
