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
//  - full prior (--prior full, the default; the scene has ego poses): segment k's reference (camera 0 at its first
//    timestamp) is known exactly from the odometry and the rig, drive_from_ref_k =
//    (world_from_cam0(t_start))⁻¹ · world_from_cam0(t_k); the model's metric predictions inside the
//    segment are placed through it. No alignment, no drift beyond the odometry's own.
//  - rig only (--prior rig): the model gets the rig calibration only and estimates the ego motion; its
//    outputs stay metric (the rig's baselines fix the scale), so segment k is placed by an SE(3) fitted
//    on its overlap views against segment k−1 as placed (a multi-camera visual odometry).
//  - no prior (--prior none; --no-prior is the same): outputs are in each segment's normalised units, so segment k is placed
//    by a Sim(3) fitted on its overlap views against segment k−1 as placed (confidence-weighted
//    Umeyama, re-weighted robustly), and the chain starts at segment 0's units.
//
// The causal stream (run_causal_stream; model.causal): one timestamp at a time through the step path,
// so a timestamp is emitted as soon as it is read (one timestamp of latency). Segments re-anchor the
// stream every L − O timestamps (the prior's anchor-relative poses stay within what training saw); the
// newer segment warms up on the O overlap timestamps while the older one still emits them, so every
// timestamp is emitted once, by [a_k + O, a_k + L) for k > 0 (DESIGN §6; docs/streaming.md). Segment k is
// placed by the odometry (full), by chaining the older segment's predicted pose of its anchor (rig:
// metric, no fit), or by a Sim(3) fitted on the overlap (none).
// Per seam (segment k against k−1 on the overlap views, both as placed): the pose disagreement
// (rotation deg, camera-centre distance in output units) and the relative depth disagreement.

#include <ATen/ATen.h>

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "trig/data/scene.h"
#include "trig/geometry/odometry_drift.h"
#include "trig/geometry/umeyama.h"
#include "trig/infer/segment_predictor.h"
#include "trig/infer/stream_plan.h"

namespace trig::infer {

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
  // The prior fed in, by prior_mode_name: "full" | "rig" | "none" (outputs aligned by Sim(3)), or
  // "fused" (the rig to the model, the drifting odometry to the pose graph).
  std::string mode;
  std::string stream_mode = "chunked";  // "chunked" | "causal"
  int64_t window = -1;   // causal: K
  bool metric = false;   // whether the output units are metres
  Eigen::Matrix4d world_from_drive = Eigen::Matrix4d::Identity();
  geometry::OdometryDrift odometry_drift;  // stated (fused mode)
  bool simulated_drift = false;             // the odometry was drifted from the scene's poses
  double model_length_factor = 1.0;         // the calibration the model's motion was divided by
};

struct StreamSummary {
  DriveInfo info;
  int64_t frames_emitted = 0;
  double seconds = 0, predict_seconds = 0;
  double peak_rss_mb = 0;
  double device_peak_mb = -1;          // the accelerator's peak allocated memory (-1: CPU or unknown)
  // Latency samples, one per emission: chunked, one per segment (its wall time: read + predict + place
  // + write, which every timestamp of the segment waits for); causal, one per timestamp.
  std::vector<double> latency_seconds;
  int64_t cache_bytes = 0;  // causal: the step path's caches, all live segments together (their peak)
  std::vector<SeamStats> seams;
  // Fused mode: the odometry's scale as the pose graph estimated it (the odometry reads s × the true
  // distance; 1 when the stated drift has no translation part) and its σ on log s.
  double odometry_scale = 1.0, odometry_scale_sigma = 0.0;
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

// The model's ego motion divided by `length_factor` (StreamOptions::model_length_factor): timestamp t
// moves rigidly, by the rigid map that takes its predicted camera 0 (ref_from_cam0) to the same pose
// with the translation divided by the factor; every view's cam_from_ref and the points of that
// timestamp follow it, the depth is unchanged (the rig keeps its shape, the scene its scale).
void scale_ego_motion(ClipPrediction& prediction, double length_factor);

// Streams `scene` through `predictor` into `sinks`. `progress(done, total)` after each segment.
// In the chunked mode a timestamp's latency is its segment's wall time (every timestamp of a segment
// is emitted when the segment is done): the p50 / p95 of latency_seconds.
StreamSummary run_stream(const data::Scene& scene, SegmentPredictor& predictor, const StreamOptions& options,
                         const std::vector<StreamSink*>& sinks,
                         const std::function<void(int64_t, int64_t)>& progress = {});

// The causal stream (see the top of this file); `progress(done, total)` after each timestamp.
StreamSummary run_causal_stream(const data::Scene& scene, StepPredictor& predictor, const StreamOptions& options,
                                const std::vector<StreamSink*>& sinks,
                                const std::function<void(int64_t, int64_t)>& progress = {});

}  // namespace trig::infer
