#pragma once
// The chunked stream over a drive (DESIGN §6 "Long drives"; docs/streaming.md).
//
// A drive is N timestamps × C cameras. It is cut into segments of L timestamps that overlap by O
// (starts L − O apart; the last segment ends at the drive's end, so it may overlap its predecessor by
// more). Each segment is one clip through a SegmentPredictor (today's non-causal model, or an oracle
// in tests); every timestamp is emitted exactly once, by the first segment that holds it, as soon as
// that segment is done. Images are read per timestamp and kept only while a segment needs them.
//
// One world frame, the *drive frame*: camera 0 at the first streamed timestamp (OpenCV axes, the
// clip convention of DESIGN §4.2 extended to the drive). `world_from_drive` (the scene's world from
// that camera) is reported, so outputs map back to the scene's own world.
//  - prior mode (the default; the scene has ego poses): segment k's reference (camera 0 at its first
//    timestamp) is known exactly from the odometry and the rig, drive_from_ref_k =
//    (world_from_cam0(t_start))⁻¹ · world_from_cam0(t_k); the model's metric predictions inside the
//    segment are placed through it. No alignment, no drift beyond the odometry's own.
//  - rig mode (--prior rig): the model gets the rig calibration only and estimates the ego motion; its
//    outputs stay metric (the rig's baselines fix the scale), so segment k is placed by an SE(3) fitted
//    on its overlap views against segment k−1 as placed (a multi-camera visual odometry).
//  - aligned mode (--no-prior): outputs are in each segment's normalised units, so segment k is placed
//    by a Sim(3) fitted on its overlap views against segment k−1 as placed (confidence-weighted
//    Umeyama, re-weighted robustly), and the chain starts at segment 0's units.
//
// The causal stream (run_causal_stream; model.causal): one timestamp at a time through the step path,
// so a timestamp is emitted as soon as it is read (one timestamp of latency). Segments re-anchor the
// stream every L − O timestamps (the prior's anchor-relative poses stay within what training saw); the
// newer segment warms up on the O overlap timestamps while the older one still emits them, so every
// timestamp is emitted once, by [a_k + O, a_k + L) for k > 0 (DESIGN §6; docs/streaming.md). Segment k is
// placed by the odometry (prior), by chaining the older segment's predicted pose of its anchor (rig:
// metric, no fit), or by a Sim(3) fitted on the overlap (aligned).
// Per seam (segment k against k−1 on the overlap views, both as placed): the pose disagreement
// (rotation deg, camera-centre distance in output units) and the relative depth disagreement.

#include <ATen/ATen.h>
#include <c10/core/Device.h>

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "trig/data/scene.h"
#include "trig/geometry/odometry_drift.h"
#include "trig/geometry/umeyama.h"
#include "trig/infer/predict.h"
#include "trig/infer/prediction.h"
#include "trig/model/trig_model.h"

namespace trig::infer {

struct StreamOptions {
  int64_t segment = 4;       // L, timestamps per segment (>= 2)
  int64_t overlap = -1;      // O, timestamps shared by consecutive segments (1 <= O < L; causal: O <= L/2); -1 = max(1, L/4)
  int64_t start = 0;         // first scene frame streamed
  int64_t max_frames = 0;    // timestamps streamed from `start`; 0 = to the end of the drive
  PriorMode prior = PriorMode::kFull;  // full: prior mode (needs ego poses); rig; none: aligned mode
  std::vector<std::string> cameras;  // subset by name, in this order; empty = all
  data::ResizeOptions resize;        // the model input size
  int64_t align_iterations = 8;      // robust re-weighting rounds of the seam alignment
  // Drifting odometry (docs/streaming.md, "Drifting odometry"): how far the scene's ego poses may
  // drift. 0,0 (the default) is exact odometry, placed as in prior mode. With a drift stated (prior
  // full only), the model gets the rig alone, and its relative motion between consecutive timestamps
  // is fused with the odometry's in a fixed-lag pose graph: odometry edges with σ_t = PCT/100 and
  // σ_θ = DEG/100 (radians) per metre travelled, model edges with the σ below.
  geometry::OdometryDrift odometry_drift;
  bool simulate_drift = false;        // first drift the scene's own poses by odometry_drift (experiments)
  double model_sigma_m = 0.05;        // the model's relative motion per timestamp: translation σ, metres
  double model_sigma_deg = 0.1;       // ... and rotation σ, degrees
  int64_t fusion_window = 32;         // timestamps the pose graph re-optimises (older ones are held)
  bool fuses_odometry() const { return !odometry_drift.exact(); }
  int64_t overlap_or_default() const { return overlap == -1 ? std::max<int64_t>(1, segment / 4) : overlap; }
  void check() const;  // trig::Error naming the option (--segment, --overlap, --start, --max-frames)
};

// A segment: scene frames [begin, end); it emits [emit_begin, end).
struct Segment {
  int64_t begin = 0, end = 0, emit_begin = 0;
};

// The segments of a drive of `scene_frames` frames (errors name the option: a drive shorter than L
// from `start`, L < 2, O >= L, ...).
std::vector<Segment> plan_segments(int64_t scene_frames, const StreamOptions& options);

// One segment (a clip of L timestamps) -> its prediction in the segment's reference frame (camera 0 at
// its first timestamp), as predict_clip gives it.
class SegmentPredictor {
 public:
  virtual ~SegmentPredictor() = default;
  virtual ClipPrediction predict(const data::Clip& segment, PriorMode prior) = 0;
  // Whether predictions with this prior are in metres (else in a per-segment normalised unit).
  virtual bool metric(PriorMode prior) const = 0;
  virtual bool has_prior() const = 0;  // whether the predictor can take a prior at all
};

// Today's (non-causal) model through infer::predict_clip.
class ModelPredictor : public SegmentPredictor {
 public:
  // bf16: the forward under CUDA bf16 autocast (outputs are float32).
  ModelPredictor(model::TrigModel& net, std::string points, c10::Device device, bool bf16 = false);
  ClipPrediction predict(const data::Clip& segment, PriorMode prior) override;
  bool metric(PriorMode prior) const override { return prior != PriorMode::kNone && has_prior(); }
  bool has_prior() const override;

 private:
  model::TrigModel& net_;
  std::string points_;
  c10::Device device_;
  bool bf16_;
};

// One causal segment: its timestamps in order, each predicted as it arrives.
class StepSession {
 public:
  virtual ~StepSession() = default;
  // One timestamp (a clip of T = 1) -> its prediction (T = 1) in the segment's reference frame, camera 0
  // at the segment's first timestamp.
  virtual ClipPrediction step(const data::Clip& timestamp) = 0;
  virtual int64_t cache_bytes() const { return 0; }
};

class StepPredictor {
 public:
  virtual ~StepPredictor() = default;
  virtual std::unique_ptr<StepSession> begin(PriorMode prior) = 0;
  virtual bool metric(PriorMode prior) const = 0;
  virtual bool has_prior() const = 0;
  virtual int64_t window() const { return -1; }  // K, for the reports
};

// A causal model's step path (TrigModel::step). A model without model.causal.enabled is refused with
// an error naming --stream-mode.
class CausalModelPredictor : public StepPredictor {
 public:
  CausalModelPredictor(model::TrigModel& net, std::string points, c10::Device device, bool bf16 = false);
  std::unique_ptr<StepSession> begin(PriorMode prior) override;
  bool metric(PriorMode prior) const override { return prior != PriorMode::kNone && has_prior(); }
  bool has_prior() const override;
  int64_t window() const override;

 private:
  model::TrigModel& net_;
  std::string points_;
  c10::Device device_;
  bool bf16_;
};

using geometry::RobustAlignment;
using geometry::robust_sim3;

// One emitted timestamp, placed in the drive frame (what the writers and the drive evaluation read).
struct EmittedFrame {
  int64_t frame = 0;  // scene frame index
  int64_t timestamp_us = 0;
  int64_t segment = 0;
  int64_t segment_begin = 0;       // the scene frame of the segment's reference
  at::Tensor images;               // [C,3,H,W] float in [0,1] (the model input)
  at::Tensor intrinsics;           // [C,3,3] float64, of the model input (the scene's calibration)
  at::Tensor depth;                // [C,H,W] output units (metres in prior mode), camera z
  at::Tensor depth_conf;           // [C,H,W] (or undefined)
  at::Tensor points;               // [C,H,W,3] drive frame, output units
  at::Tensor points_conf;          // [C,H,W] (or undefined)
  at::Tensor world_from_cam;       // [C,4,4] float64, drive frame (rigid; translation in output units)
  at::Tensor cam_from_ref;         // [C,4,4] float64, as predicted within the segment
  at::Tensor points_in_ref;        // [C,H,W,3] as predicted within the segment (its units)
  double scale = 1.0;              // output units per segment unit (aligned mode; 1 with the prior)
  // Prior mode: camera 0's pose from the odometry that was fed in (drive frame), for the reports of the
  // odometry's own error; undefined in the rig and aligned modes.
  std::optional<Eigen::Matrix4d> odometry_drive_from_cam0;
  Eigen::Matrix4d scene_drive_from_cam0 = Eigen::Matrix4d::Identity();  // the scene's own pose (its ground truth, if any)
};

struct SeamStats {
  int64_t segment = 0;                   // the later segment of the seam
  int64_t frames = 0;                    // overlap timestamps compared
  double rotation_deg = 0, translation = 0;  // mean over the overlap views
  double depth_rel = 0;                  // mean |d_k − d_{k−1}| / d_{k−1} over pixels valid in both
  int64_t align_inliers = -1;            // aligned mode: points kept by the robust fit (-1 = prior mode)
  double align_rms = 0;
  double align_scale = 1;
  // Why the seam's fit failed (a degenerate overlap); empty when it was fitted or needs none. A failed
  // seam's segment is chained: placed where the previous segment put its first view.
  std::string failure;
};

struct DriveInfo {
  std::string scene;
  std::vector<std::string> cameras;
  int64_t frames = 0;    // timestamps to be emitted
  int64_t segments = 0;
  int64_t segment_length = 0, overlap = 0;
  int64_t height = 0, width = 0;  // the model input size
  std::string mode;      // "prior" | "rig" | "aligned" | "fused" (rig-only model + drifting odometry)
  std::string stream_mode = "chunked";  // "chunked" | "causal"
  int64_t window = -1;   // causal: K
  bool metric = false;   // whether the output units are metres
  Eigen::Matrix4d world_from_drive = Eigen::Matrix4d::Identity();
  geometry::OdometryDrift odometry_drift;  // stated (fused mode)
  bool simulated_drift = false;             // the odometry was drifted from the scene's poses
};

struct StreamSummary {
  DriveInfo info;
  int64_t frames_emitted = 0;
  double seconds = 0, predict_seconds = 0;
  double peak_rss_mb = 0;
  double device_peak_mb = -1;          // the accelerator's peak allocated memory (-1: CPU or unknown)
  // A timestamp's latency: chunked, the wall time of each segment (read + predict + place + write), as
  // every timestamp of a segment waits for it; causal, the wall time of each timestamp.
  std::vector<double> segment_seconds;
  int64_t cache_bytes = 0;  // causal: the step path's caches, all live segments together (their peak)
  std::vector<SeamStats> seams;
};

// Receives a drive as it is streamed: begin once, then frames in order (each exactly once) and the
// seams as they are measured, then end.
class StreamSink {
 public:
  virtual ~StreamSink() = default;
  virtual void begin(const DriveInfo& info) = 0;
  virtual void frame(const EmittedFrame& frame) = 0;
  virtual void seam(const SeamStats& seam) = 0;
  virtual void end(const StreamSummary& summary) = 0;
};

// Streams `scene` through `predictor` into `sinks`. `progress(done, total)` after each segment.
// In the chunked mode a timestamp's latency is its segment's wall time (every timestamp of a segment
// is emitted when the segment is done): the p50 / p95 of segment_seconds.
StreamSummary run_stream(const data::Scene& scene, SegmentPredictor& predictor, const StreamOptions& options,
                         const std::vector<StreamSink*>& sinks,
                         const std::function<void(int64_t, int64_t)>& progress = {});

// The causal segments of a drive: a_k = start + k·(L − O), each [a_k, a_k + L) with the last one
// running to the drive's end; emit_begin = a_k + O (a_0 for the first).
std::vector<Segment> plan_causal_segments(int64_t scene_frames, const StreamOptions& options);

// The causal stream (see the top of this file); `progress(done, total)` after each timestamp.
StreamSummary run_causal_stream(const data::Scene& scene, StepPredictor& predictor, const StreamOptions& options,
                                const std::vector<StreamSink*>& sinks,
                                const std::function<void(int64_t, int64_t)>& progress = {});

}  // namespace trig::infer
