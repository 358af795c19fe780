#include "trig/infer/stream.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <optional>

#include <spdlog/spdlog.h>

#include "trig/core/compat.h"
#include "trig/core/error.h"
#include "trig/core/runtime.h"
#include "trig/data/sampler.h"
#include "trig/geometry/pose_graph.h"
#include "trig/geometry/transform.h"
#include "trig/infer/predict.h"

namespace trig::infer {
namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Single-timestamp clips read on demand and dropped once no later segment needs them, so the drive is
// never held beyond the current segment.
class FrameCache {
 public:
  FrameCache(const data::Scene& scene, std::vector<int64_t> cameras, data::ResizeOptions resize)
      : scene_(scene), cameras_(std::move(cameras)), resize_(resize) {}

  // The clip of frames [begin, end); frames before `begin` are forgotten.
  data::Clip segment(int64_t begin, int64_t end) {
    for (auto it = cache_.begin(); it != cache_.end();) it = it->first < begin ? cache_.erase(it) : std::next(it);
    std::vector<at::Tensor> images, intrinsics, world, views, depth;
    data::Clip out;
    for (int64_t f = begin; f < end; ++f) {
      auto it = cache_.find(f);
      if (it == cache_.end()) {
        data::ClipRef ref;
        ref.frames = {f};
        ref.cameras = cameras_;
        it = cache_.emplace(f, data::load_clip(scene_, ref, resize_)).first;
      }
      const auto& c = it->second;
      images.push_back(c.images);
      intrinsics.push_back(c.intrinsics);
      world.push_back(c.world_from_ego);
      views.push_back(data::world_from_cam(c));
      depth.push_back(c.depth);
      out.frame_indices.push_back(f);
      out.timestamps_us.push_back(c.timestamps_us[0]);
      if (f == begin) {
        out.dataset = c.dataset;
        out.scene = c.scene;
        out.camera_names = c.camera_names;
        out.ego_from_cam = c.ego_from_cam;
      }
    }
    out.images = at::cat(images);
    out.intrinsics = at::cat(intrinsics);
    out.world_from_ego = at::cat(world);
    out.world_from_cam = at::cat(views);
    out.depth = at::cat(depth);
    return out;
  }

 private:
  const data::Scene& scene_;
  std::vector<int64_t> cameras_;
  data::ResizeOptions resize_;
  std::map<int64_t, data::Clip> cache_;
};

// Where a segment's outputs go: the similarity drive_from_segment [4,4] float64 [sR t; 0 1] (rigid,
// s = 1, in the metric modes), with its s.
struct Placement {
  at::Tensor drive_from_segment = at::eye(4, at::kDouble);
  double scale = 1.0;
};

// The views of one segment's timestamp placed in the drive frame.
EmittedFrame place(const data::Clip& clip, const ClipPrediction& pred, int64_t t, const Placement& p, int64_t segment) {
  EmittedFrame e;
  e.frame = clip.frame_indices[t];
  e.timestamp_us = clip.timestamps_us[t];
  e.segment = segment;
  e.segment_begin = clip.frame_indices[0];
  e.images = clip.images[t];
  e.intrinsics = clip.intrinsics[t];
  e.scale = p.scale;
  const auto rot = p.drive_from_segment.narrow(0, 0, 3).narrow(1, 0, 3) / p.scale;  // R of the similarity
  const auto trans = p.drive_from_segment.narrow(0, 0, 3).select(1, 3);
  e.cam_from_ref = pred.cam_from_ref[t].to(at::kDouble);
  e.points_in_ref = pred.points[t];
  const auto ref_from_cam = geometry::invert_rigid(e.cam_from_ref);  // [C,4,4]
  const auto r = at::matmul(rot, geometry::rotation_of(ref_from_cam));
  const auto c = at::matmul(geometry::translation_of(ref_from_cam), rot.t()) * p.scale + trans;
  e.world_from_cam = geometry::make_transform(r, c);
  const auto pts = e.points_in_ref.to(at::kDouble);
  e.points = (at::matmul(pts, rot.t()) * p.scale + trans).to(e.points_in_ref.scalar_type());
  e.depth = p.scale == 1.0 ? pred.depth[t] : pred.depth[t] * p.scale;
  if (pred.depth_conf.defined()) e.depth_conf = pred.depth_conf[t];
  if (pred.points_conf.defined()) e.points_conf = pred.points_conf[t];
  return e;
}

// How segment k and k−1 disagree on the timestamps both placed.
SeamStats seam_stats(const std::map<int64_t, EmittedFrame>& previous, const std::map<int64_t, EmittedFrame>& current,
                     int64_t segment) {
  SeamStats s;
  s.segment = segment;
  double rot = 0, trans = 0, rel = 0;
  int64_t views = 0, pixels = 0;
  for (const auto& [f, b] : current) {
    const auto it = previous.find(f);
    if (it == previous.end()) continue;
    const auto& a = it->second;
    ++s.frames;
    const auto angle = geometry::relative_rotation_angle(geometry::rotation_of(a.world_from_cam),
                                                         geometry::rotation_of(b.world_from_cam));
    rot += angle.sum().item<double>() * 180.0 / M_PI;
    trans += (geometry::translation_of(a.world_from_cam) - geometry::translation_of(b.world_from_cam)).norm(2, -1).sum().item<double>();
    views += a.world_from_cam.size(0);
    const auto da = a.depth.to(at::kDouble), db = b.depth.to(at::kDouble);
    const auto valid = (da > 0) & (db > 0) & da.isfinite() & db.isfinite();
    pixels += valid.sum().item<int64_t>();
    rel += ((da - db).abs() / da.clamp_min(1e-12)).masked_select(valid).sum().item<double>();
  }
  if (views > 0) {
    s.rotation_deg = rot / views;
    s.translation = trans / views;
  }
  s.depth_rel = pixels > 0 ? rel / pixels : std::nan("");
  return s;
}


// A segment whose seam could not be fitted: its reference (camera 0 at `anchor`'s timestamp) is put
// where the previous segment placed that view, in the previous segment's scale.
Placement chained_placement(const EmittedFrame& anchor) {
  Placement p;
  p.scale = anchor.scale;
  p.drive_from_segment = anchor.world_from_cam[0].clone();
  p.drive_from_segment.narrow(0, 0, 3).narrow(1, 0, 3).mul_(anchor.scale);
  return p;
}

// Places a segment by its overlap with the previous one: points [H,W,3] (and confidences) of the
// overlap timestamps, in order from `first`, fitted against the previous segment's placed frames.
// A degenerate overlap (fewer than 3 confident points, zero variance) is no reason to lose the drive:
// the fit's error goes into `alignment.failure` and the segment is chained instead (chained_placement).
void fit_overlap(const std::vector<at::Tensor>& points, const std::vector<at::Tensor>& conf, int64_t first,
                 const std::map<int64_t, EmittedFrame>& previous, PriorMode prior, int64_t iterations,
                 const std::string& scene, int64_t segment, Placement& p, SeamStats& alignment) {
  std::vector<at::Tensor> src, dst, w;
  int64_t f = first;
  for (size_t i = 0; i < points.size(); ++i, ++f) {
    const auto it = previous.find(f);
    if (it == previous.end()) continue;
    src.push_back(points[i].reshape({-1, 3}));
    dst.push_back(it->second.points.reshape({-1, 3}));
    const auto wa = it->second.points_conf.defined() ? it->second.points_conf.reshape({-1}) : at::ones({src.back().size(0)});
    const auto wb = conf[i].defined() ? conf[i].reshape({-1}) : at::ones({src.back().size(0)});
    w.push_back(wa.to(at::kDouble) * wb.to(at::kDouble));
  }
  TRIG_CHECK(!src.empty(), scene, "--overlap", "segment ", segment, " shares no timestamp with segment ", segment - 1);
  const bool with_scale = prior == PriorMode::kNone;
  RobustAlignment fit;
  try {
    fit = robust_sim3(at::cat(src), at::cat(dst), at::cat(w), iterations, with_scale);
  } catch (const Error& e) {
    alignment.failure = e.reason();
    p = chained_placement(previous.at(first));
    spdlog::warn("{}: seam {} not aligned ({}); segment {} placed where segment {} put its first view", scene, segment,
                 alignment.failure, segment, segment - 1);
    return;
  }
  p.drive_from_segment = fit.transform.matrix();
  p.scale = fit.transform.scale;
  alignment.align_inliers = fit.inliers;
  alignment.align_rms = fit.rms;
  alignment.align_scale = fit.transform.scale;
}

// A seam's statistics with the alignment fit that placed its later segment (or the fit's failure).
SeamStats with_alignment(SeamStats seam, const SeamStats& alignment) {
  seam.align_inliers = alignment.align_inliers;
  seam.align_rms = alignment.align_rms;
  seam.align_scale = alignment.align_scale;
  seam.failure = alignment.failure;
  return seam;
}

// One line naming the scene when every seam of a drive failed (a drive of one segment has none).
void check_some_seam_fitted(const StreamSummary& summary, const std::string& scene) {
  int64_t failed = 0;
  for (const auto& s : summary.seams) failed += s.failure.empty() ? 0 : 1;
  TRIG_CHECK(summary.seams.empty() || failed < static_cast<int64_t>(summary.seams.size()), scene,
             summary.info.mode == "none" ? "--prior none" : "--prior rig", "every seam (", failed,
             ") failed to align, the first: ", summary.seams.front().failure);
}

Eigen::Matrix4d world_from_cam0(const data::Scene& scene, int64_t frame, int64_t camera) {
  return data::world_from_cam(scene.info(), frame, camera);
}

// The odometry the stream is fed: the scene's ego poses, or (simulate_drift) those poses drifted by
// the stated model from the first streamed frame on; camera 0's pose per frame, asked in order.
class OdometrySource {
 public:
  OdometrySource(const data::Scene& scene, int64_t camera0, int64_t first, const StreamOptions& options)
      : scene_(scene), camera0_(camera0), first_(first), next_(first), drift_(options.odometry_drift),
        simulate_(options.simulate_drift) {}

  Eigen::Matrix4d world_from_cam0_at(int64_t frame) {
    const auto& info = scene_.info();
    TRIG_CHECK(frame >= first_ && frame < static_cast<int64_t>(info.frames.size()), info.scene, "odometry", "frame ", frame,
               " is outside the stream");
    if (!simulate_) return world_from_cam0(scene_, frame, camera0_);
    for (; next_ <= frame; ++next_) {
      const Eigen::Matrix4d& truth = info.frames[next_].world_from_ego;
      drifted_ = next_ == first_ ? truth : Eigen::Matrix4d(drifted_ * geometry::drift_step(geometry::invert_rigid(last_truth_) * truth, drift_));
      last_truth_ = truth;
      cache_[next_] = drifted_;
      for (auto it = cache_.begin(); it != cache_.end() && it->first + 64 < next_;) it = cache_.erase(it);
    }
    const auto it = cache_.find(frame);
    TRIG_CHECK(it != cache_.end(), info.scene, "odometry", "frame ", frame, " was asked after it was forgotten");
    // The drift moves the ego frame; the camera keeps its own pose relative to it (its exposure).
    return Eigen::Matrix4d(it->second * geometry::invert_rigid(info.frames[frame].world_from_ego) * world_from_cam0(scene_, frame, camera0_));
  }

 private:
  const data::Scene& scene_;
  int64_t camera0_, first_, next_;
  geometry::OdometryDrift drift_;
  bool simulate_;
  Eigen::Matrix4d drifted_ = Eigen::Matrix4d::Identity(), last_truth_ = Eigen::Matrix4d::Identity();
  std::map<int64_t, Eigen::Matrix4d> cache_;  // the last 64 frames' drifted ego poses
};

// The fixed-lag fusion of the odometry with the model's relative motion (fused mode): one node per
// timestamp (camera 0's pose in the drive frame, the first one fixed), an odometry edge and one model
// edge per segment between consecutive timestamps.
class MotionFusion {
 public:
  MotionFusion(const StreamOptions& options, int64_t first) : options_(options), first_(first) {
    // A stated translation drift is a scale bias: the graph estimates it, with the statement as its prior.
    if (scaled()) graph_.estimate_scale(options_.odometry_drift.scale_pct / 100.0);
  }
  bool scaled() const { return options_.estimate_odometry_scale && options_.odometry_drift.scale_pct > 0; }
  double odometry_scale() const { return graph_.scale(); }
  double odometry_scale_sigma() const { return graph_.scale_sigma_log(); }

  // Adds timestamp `frame` (once; later calls are ignored) with its odometry edge from the previous
  // timestamp: `drive_from_cam0` is the odometry's pose of camera 0 (drive frame).
  void add_timestamp(int64_t frame, const Eigen::Matrix4d& drive_from_cam0) {
    if (graph_.has_node(frame)) return;
    if (frame == first_) {
      graph_.add_node(frame, Eigen::Matrix4d::Identity(), true);
    } else {
      const Eigen::Matrix4d step = geometry::invert_rigid(last_odometry_) * drive_from_cam0;
      graph_.add_node(frame, graph_.pose(frame - 1) * step);
      const double metres = step.topRightCorner<3, 1>().norm();
      const double st = std::max(options_.odometry_drift.scale_pct / 100.0 * metres, 1e-4);
      const double sr = std::max(options_.odometry_drift.heading_deg_per_100m / 100.0 * M_PI / 180.0 * metres, 1e-6);
      graph_.add_edge({frame - 1, frame, step, {sr, sr, sr, st, st, st}, scaled()});
    }
    last_odometry_ = drive_from_cam0;
  }

  // A model edge: camera 0's motion between two timestamps as one segment predicted them (its
  // cam_from_ref of camera 0 at each, [4,4]).
  void add_model_edge(int64_t from, int64_t to, const at::Tensor& cam_from_ref_from, const at::Tensor& cam_from_ref_to) {
    const double sr = options_.model_sigma_deg * M_PI / 180.0, st = options_.model_sigma_m;
    const Eigen::Matrix4d a = geometry::to_matrix4d(cam_from_ref_from.to(at::kDouble));
    const Eigen::Matrix4d b = geometry::to_matrix4d(cam_from_ref_to.to(at::kDouble));
    graph_.add_edge({from, to, a * geometry::invert_rigid(b), {sr, sr, sr, st, st, st}});
  }

  // Re-optimises the window of the last fusion_window timestamps up to `last`; older ones are held,
  // and forgotten once no edge can reach them.
  void solve_until(int64_t last) {
    const int64_t window_begin = last + 1 - options_.fusion_window;
    graph_.fix_before(std::max(first_ + 1, window_begin));
    graph_.solve(50);
    graph_.forget_before(window_begin - 1);
  }

  // A chunked segment: its timestamps with their odometry edges, its predicted camera-0 motion
  // between consecutive timestamps, then the window ending at its last timestamp.
  void add_segment(const data::Clip& clip, const ClipPrediction& pred, const std::function<Eigen::Matrix4d(int64_t)>& odometry) {
    const auto& frames = clip.frame_indices;
    for (const int64_t f : frames) add_timestamp(f, odometry(f));
    const auto cam0 = pred.cam_from_ref.select(1, 0);  // [T,4,4]
    for (size_t t = 1; t < frames.size(); ++t)
      add_model_edge(frames[t - 1], frames[t], cam0[static_cast<int64_t>(t) - 1], cam0[static_cast<int64_t>(t)]);
    solve_until(frames.back());
  }

  // drive_from_ref of timestamp t of the segment: its camera 0 lands on the fused pose.
  at::Tensor drive_from_ref(const ClipPrediction& pred, int64_t t, int64_t frame) const {
    return geometry::to_tensor(graph_.pose(frame) * geometry::to_matrix4d(pred.cam_from_ref[t][0].to(at::kDouble)));
  }

 private:
  const StreamOptions& options_;
  int64_t first_;
  geometry::PoseGraph graph_;
  Eigen::Matrix4d last_odometry_ = Eigen::Matrix4d::Identity();
};

DriveInfo drive_info(const data::Scene& scene, const std::vector<int64_t>& cameras, const std::vector<Segment>& plan,
                     const StreamOptions& options, PriorMode prior, bool metric) {
  const auto& info = scene.info();
  DriveInfo di;
  di.scene = info.scene;
  for (auto c : cameras) di.cameras.push_back(info.cameras[c].name);
  di.frames = plan.back().end - plan.front().begin;
  di.segments = static_cast<int64_t>(plan.size());
  di.segment_length = options.segment;
  di.overlap = options.overlap_or_default();
  di.height = options.resize.height;
  di.width = options.resize.width;
  di.mode = prior_mode_name(prior);
  di.metric = metric;
  di.world_from_drive = world_from_cam0(scene, plan.front().begin, cameras[0]);
  di.model_length_factor = options.model_length_factor;
  return di;
}

}  // namespace

void scale_ego_motion(ClipPrediction& prediction, double length_factor) {
  if (length_factor == 1.0) return;
  TRIG_CHECK(length_factor > 0 && std::isfinite(length_factor), "", "--model-length-factor", "must be > 0, got ", length_factor);
  auto& cam_from_ref = prediction.cam_from_ref;
  const auto pose_type = cam_from_ref.scalar_type();
  auto poses = cam_from_ref.to(at::kDouble).clone();  // [T,C,4,4]
  std::vector<at::Tensor> points;
  for (int64_t t = 0; t < poses.size(0); ++t) {
    const Eigen::Matrix4d ref_from_cam0 = geometry::invert_rigid(geometry::to_matrix4d(poses[t][0]));
    Eigen::Matrix4d scaled = ref_from_cam0;
    scaled.topRightCorner<3, 1>() /= length_factor;
    const Eigen::Matrix4d moved_from_ref = scaled * geometry::invert_rigid(ref_from_cam0);
    poses[t] = at::matmul(poses[t], geometry::to_tensor(geometry::invert_rigid(moved_from_ref)));
    if (prediction.points.defined()) {
      const auto m = geometry::to_tensor(moved_from_ref).to(prediction.points.scalar_type());
      const auto p = prediction.points[t];  // [C,H,W,3]
      points.push_back(at::matmul(p, m.slice(0, 0, 3).slice(1, 0, 3).t()) + m.slice(0, 0, 3).select(1, 3));
    }
  }
  cam_from_ref = poses.to(pose_type);
  if (prediction.points.defined()) prediction.points = at::stack(points);
}

StreamSummary run_stream(const data::Scene& scene, SegmentPredictor& predictor, const StreamOptions& options,
                         const std::vector<StreamSink*>& sinks, const std::function<void(int64_t, int64_t)>& progress) {
  const auto t0 = Clock::now();
  const auto& info = scene.info();
  const auto plan = plan_segments(static_cast<int64_t>(info.frames.size()), options);
  data::ClipOptions copt;
  copt.cameras = options.cameras;
  const auto cameras = data::select_cameras(scene, copt);
  const bool fused = options.fuses_odometry();
  TRIG_CHECK(!fused || predictor.has_prior(), info.scene, "--odometry-drift",
             "the fusion needs a model with a prior input (the rig makes its motion metric)");
  // Fused mode: the model gets the rig alone and estimates the motion; the odometry enters the pose graph.
  const PriorMode prior = !predictor.has_prior() ? PriorMode::kNone : fused ? PriorMode::kRig : options.prior;
  const bool use_prior = prior == PriorMode::kFull;

  StreamSummary summary;
  auto& di = summary.info;
  di = drive_info(scene, cameras, plan, options, prior, predictor.metric(prior));
  OdometrySource odometry(scene, cameras[0], plan.front().begin, options);
  if (fused) {
    di.mode = "fused";
    di.odometry_drift = options.odometry_drift;
    di.simulated_drift = options.simulate_drift;
  }
  const Eigen::Matrix4d drive_from_world = geometry::invert_rigid(di.world_from_drive);
  // Camera 0 by the odometry that is fed in (prior and fused modes), in the drive frame.
  auto odometry_drive_from_cam0 = [&](int64_t f) { return Eigen::Matrix4d(drive_from_world * odometry.world_from_cam0_at(f)); };
  MotionFusion fusion(options, plan.front().begin);
  for (auto* s : sinks) s->begin(di);

  FrameCache cache(scene, cameras, options.resize);
  std::map<int64_t, EmittedFrame> previous;  // segment k−1's placed timestamps that segment k also holds
  for (size_t k = 0; k < plan.size(); ++k) {
    const auto ts = Clock::now();
    const auto& seg = plan[k];
    const auto clip = cache.segment(seg.begin, seg.end);
    const auto tp = Clock::now();
    auto pred = predictor.predict(clip, prior);
    summary.predict_seconds += seconds_since(tp);
    if (prior == PriorMode::kRig) scale_ego_motion(pred, options.model_length_factor);
    TRIG_CHECK(pred.depth.dim() == 4 && pred.depth.size(0) == seg.end - seg.begin, info.scene, "prediction",
               "segment ", k, ": expected [", seg.end - seg.begin, ",C,H,W] depth, got ", pred.depth.sizes());

    Placement p;
    SeamStats alignment;
    if (fused) {
      fusion.add_segment(clip, pred, odometry_drive_from_cam0);  // each timestamp placed by its fused pose below
    } else if (use_prior) {
      // The segment's reference is camera 0 at its first timestamp, known from the odometry and the rig.
      if (seg.begin != plan.front().begin) p.drive_from_segment = geometry::to_tensor(odometry_drive_from_cam0(seg.begin));
    } else if (k > 0) {
      // Fit drive_from_seg on the overlap views: this segment's points against segment k−1's as placed
      // (a Sim(3) in normalised units; an SE(3) with the rig, whose outputs are metric).
      std::vector<at::Tensor> pts, conf;
      for (int64_t f = seg.begin; f < seg.end; ++f) {
        if (!previous.count(f)) continue;
        pts.push_back(pred.points[f - seg.begin]);
        conf.push_back(pred.points_conf.defined() ? pred.points_conf[f - seg.begin] : at::Tensor());
      }
      fit_overlap(pts, conf, seg.begin, previous, prior, options.align_iterations, info.scene, static_cast<int64_t>(k), p,
                  alignment);
    }

    std::map<int64_t, EmittedFrame> placed;
    const int64_t next_begin = k + 1 < plan.size() ? plan[k + 1].begin : seg.end;
    for (int64_t f = seg.begin; f < seg.end; ++f) {
      const bool emit = f >= seg.emit_begin, keep = f >= next_begin, compare = previous.count(f) > 0;
      if (!emit && !keep && !compare) continue;
      Placement pf = p;
      if (fused) pf.drive_from_segment = fusion.drive_from_ref(pred, f - seg.begin, f);
      auto e = place(clip, pred, f - seg.begin, pf, static_cast<int64_t>(k));
      if (use_prior || fused) {
        e.odometry_drive_from_cam0 = odometry_drive_from_cam0(f);
        e.scene_drive_from_cam0 = drive_from_world * world_from_cam0(scene, f, cameras[0]);
      }
      placed.emplace(f, std::move(e));
    }
    if (k > 0) {
      const auto seam = with_alignment(seam_stats(previous, placed, static_cast<int64_t>(k)), alignment);
      for (auto* s : sinks) s->seam(seam);
      summary.seams.push_back(seam);
    }
    for (int64_t f = seg.emit_begin; f < seg.end; ++f) {
      for (auto* s : sinks) s->frame(placed.at(f));
      ++summary.frames_emitted;
    }
    summary.latency_seconds.push_back(seconds_since(ts));
    previous.clear();
    for (auto& [f, e] : placed)
      if (f >= next_begin) previous.emplace(f, std::move(e));
    if (progress) progress(static_cast<int64_t>(k + 1), static_cast<int64_t>(plan.size()));
  }
  summary.seconds = seconds_since(t0);
  summary.peak_rss_mb = resident_peak_mb();
  summary.odometry_scale = fusion.odometry_scale();
  summary.odometry_scale_sigma = fusion.odometry_scale_sigma();
  for (auto* s : sinks) s->end(summary);
  check_some_seam_fitted(summary, info.scene);
  return summary;
}

namespace {

// A live causal segment.
struct LiveSegment {
  int64_t index = 0;
  Segment range;
  std::unique_ptr<StepSession> session;
  Placement placement;
  bool placed = false;
  std::map<int64_t, EmittedFrame> overlap;                        // placed frames shared with a neighbour
  std::vector<std::pair<data::Clip, ClipPrediction>> pending;     // no prior: before its placement
  at::Tensor last_cam0;   // fused: camera 0's cam_from_ref at last_frame, as this segment predicted it
  int64_t last_frame = -1;
};

}  // namespace

StreamSummary run_causal_stream(const data::Scene& scene, StepPredictor& predictor, const StreamOptions& options,
                                const std::vector<StreamSink*>& sinks, const std::function<void(int64_t, int64_t)>& progress) {
  const auto t0 = Clock::now();
  const auto& info = scene.info();
  const auto plan = plan_causal_segments(static_cast<int64_t>(info.frames.size()), options);
  data::ClipOptions copt;
  copt.cameras = options.cameras;
  const auto cameras = data::select_cameras(scene, copt);
  const bool fused = options.fuses_odometry();
  TRIG_CHECK(!fused || predictor.has_prior(), info.scene, "--odometry-drift",
             "the fusion needs a model with a prior input (the rig makes its motion metric)");
  // Fused mode: the model gets the rig alone; the odometry enters the pose graph, one timestamp at a time.
  const PriorMode prior = !predictor.has_prior() ? PriorMode::kNone : fused ? PriorMode::kRig : options.prior;

  StreamSummary summary;
  auto& di = summary.info;
  di = drive_info(scene, cameras, plan, options, prior, predictor.metric(prior));
  di.stream_mode = "causal";
  di.window = predictor.window();
  if (fused) {
    di.mode = "fused";
    di.odometry_drift = options.odometry_drift;
    di.simulated_drift = options.simulate_drift;
  }
  const int64_t first = plan.front().begin, stop = plan.back().end;
  const Eigen::Matrix4d drive_from_world = geometry::invert_rigid(di.world_from_drive);
  OdometrySource odometry(scene, cameras[0], first, options);
  auto odometry_drive_from_cam0 = [&](int64_t f) { return Eigen::Matrix4d(drive_from_world * odometry.world_from_cam0_at(f)); };
  MotionFusion fusion(options, first);
  for (auto* s : sinks) s->begin(di);

  std::vector<std::unique_ptr<LiveSegment>> live;  // oldest first; at most two
  size_t next = 0;
  for (int64_t f = first; f < stop; ++f) {
    const auto ts = Clock::now();
    if (next < plan.size() && plan[next].begin == f) {
      auto seg = std::make_unique<LiveSegment>();
      seg->index = static_cast<int64_t>(next);
      seg->range = plan[next];
      seg->session = predictor.begin(prior);
      if (next == 0 || fused) {
        seg->placed = true;  // the drive frame is segment 0's reference; fused: every timestamp by the graph
      } else if (prior == PriorMode::kFull) {
        seg->placement.drive_from_segment = geometry::to_tensor(drive_from_world * world_from_cam0(scene, f, cameras[0]));
        seg->placed = true;
      }
      live.push_back(std::move(seg));
      ++next;
    }
    data::ClipRef ref;
    ref.frames = {f};
    ref.cameras = cameras;
    const auto clip = data::load_clip(scene, ref, options.resize);

    std::vector<ClipPrediction> preds;
    for (auto& seg : live) {
      const auto tp = Clock::now();
      preds.push_back(seg->session->step(clip));
      summary.predict_seconds += seconds_since(tp);
      if (prior == PriorMode::kRig) scale_ego_motion(preds.back(), options.model_length_factor);
      TRIG_CHECK(preds.back().depth.dim() == 4 && preds.back().depth.size(0) == 1, info.scene, "prediction", "frame ", f,
                 ": expected [1,C,H,W] depth, got ", preds.back().depth.sizes());
    }
    if (fused) {
      // The odometry edge to this timestamp, each live segment's predicted motion from the previous one,
      // then the window ending here: every timestamp is placed as soon as it is read.
      fusion.add_timestamp(f, odometry_drive_from_cam0(f));
      for (size_t i = 0; i < live.size(); ++i) {
        const auto cam0 = preds[i].cam_from_ref[0][0];
        if (live[i]->last_cam0.defined() && live[i]->last_frame == f - 1) fusion.add_model_edge(f - 1, f, live[i]->last_cam0, cam0);
        live[i]->last_cam0 = cam0.clone();
        live[i]->last_frame = f;
      }
      fusion.solve_until(f);
    }
    for (size_t i = 0; i < live.size(); ++i) {
      auto& seg = *live[i];
      auto pred = std::move(preds[i]);
      if (!seg.placed && prior == PriorMode::kRig && i > 0 && f == seg.range.begin) {
        // Chain the ego poses: the older segment's predicted (metric) pose of this segment's anchor.
        seg.placement.drive_from_segment = live[i - 1]->overlap.at(f).world_from_cam[0].clone();
        seg.placed = true;
      }
      if (!seg.placed) {
        seg.pending.emplace_back(clip, std::move(pred));
        const bool overlap_done = f + 1 == seg.range.emit_begin;
        if (overlap_done) {
          std::vector<at::Tensor> pts, conf;
          for (const auto& [c, p] : seg.pending) {
            pts.push_back(p.points[0]);
            conf.push_back(p.points_conf.defined() ? p.points_conf[0] : at::Tensor());
          }
          SeamStats alignment;
          fit_overlap(pts, conf, seg.range.begin, live[i - 1]->overlap, prior, options.align_iterations, info.scene,
                      seg.index, seg.placement, alignment);
          seg.placed = true;
          for (const auto& [c, p] : seg.pending)
            seg.overlap.emplace(c.frame_indices[0], place(c, p, 0, seg.placement, seg.index));
          seg.pending.clear();
          const auto seam = with_alignment(seam_stats(live[i - 1]->overlap, seg.overlap, seg.index), alignment);
          for (auto* s : sinks) s->seam(seam);
          summary.seams.push_back(seam);
        }
        continue;
      }
      Placement pf = seg.placement;
      if (fused) pf.drive_from_segment = fusion.drive_from_ref(pred, 0, f);
      auto placed = place(clip, pred, 0, pf, seg.index);
      if (prior == PriorMode::kFull || fused) {
        placed.scene_drive_from_cam0 = drive_from_world * world_from_cam0(scene, f, cameras[0]);
        placed.odometry_drive_from_cam0 = fused ? odometry_drive_from_cam0(f) : placed.scene_drive_from_cam0;
      }
      // Kept while a neighbour shares the timestamp: this segment's warm-up, or the newer one's.
      const bool keep = (i > 0 && f < seg.range.emit_begin) || i + 1 < live.size();
      const bool emits = f >= seg.range.emit_begin && (i + 1 == live.size() || f < live[i + 1]->range.emit_begin);
      if (emits) {
        for (auto* s : sinks) s->frame(placed);
        ++summary.frames_emitted;
      }
      if (keep) seg.overlap.emplace(f, std::move(placed));
      if (i > 0 && prior != PriorMode::kNone && f + 1 == seg.range.emit_begin) {
        auto seam = seam_stats(live[i - 1]->overlap, seg.overlap, seg.index);
        for (auto* s : sinks) s->seam(seam);
        summary.seams.push_back(seam);
      }
    }
    int64_t bytes = 0;
    for (const auto& seg : live) bytes += seg->session->cache_bytes();
    summary.cache_bytes = std::max(summary.cache_bytes, bytes);
    // Retire the older segment after its last timestamp; the newer one forgets its warm-up frames.
    if (!live.empty() && live.front()->range.end == f + 1) {
      live.erase(live.begin());
      if (!live.empty()) {
        auto& o = live.front()->overlap;
        for (auto it = o.begin(); it != o.end();) it = it->first < live.front()->range.emit_begin ? o.erase(it) : std::next(it);
      }
    }
    summary.latency_seconds.push_back(seconds_since(ts));
    if (progress) progress(f - first + 1, stop - first);
  }
  summary.seconds = seconds_since(t0);
  summary.peak_rss_mb = resident_peak_mb();
  summary.odometry_scale = fusion.odometry_scale();
  summary.odometry_scale_sigma = fusion.odometry_scale_sigma();
  for (auto* s : sinks) s->end(summary);
  check_some_seam_fitted(summary, info.scene);
  return summary;
}

}  // namespace trig::infer
