#pragma once
// Scoring a whole drive (a `trig_infer --stream` output against its scene; docs/streaming.md).
//
//  - ATE: RMSE of the camera centres of every view (metres), unaligned (the stream's output frame is
//    the drive frame, so a metric stream is compared as it is) and after the least-squares SE(3) and
//    Sim(3) (Umeyama) alignment of the predicted centres to the ground truth.
//  - RPE as the KITTI odometry benchmark defines it (devkit evaluate_odometry.cpp, Geiger et al. 2012):
//    for each first frame i (every `rpe_step` frames) and each length ℓ, the first frame j whose
//    ground-truth path length from i exceeds ℓ; E = (P_i⁻¹P_j)⁻¹ (G_i⁻¹G_j) of camera 0's
//    world_from_cam; t_err = ‖t(E)‖/ℓ, r_err = angle(R(E))/ℓ, averaged over all (i, ℓ) and reported as
//    translation % and rotation deg per 100 m. KITTI's lengths are 100…800 m for drives of 1–5 km;
//    the default here is {25, 50, 100, 200} m, which fit the synthetic drives (~1 km for 200
//    timestamps) and nuScenes' 20-s scenes (~100–200 m). A trajectory that is not metric is scored
//    after its Sim(3) alignment.
//  - Depth per timestamp: Abs Rel and δ<1.25 of the depth PNGs against the ground-truth camera-z depth
//    at the same size, pooled over the timestamp's views (GT depth in [min_depth, max_depth]); a
//    non-metric stream's depth is multiplied by the trajectory's Sim(3) scale (one scale per drive).
//  - Acc/Comp of the fused cloud (drive.ply), cropped around the trajectory: per block of
//    `block_frames` timestamps, the region within `crop_radius` metres of the block's camera-0 track;
//    there, the cloud's points against the ground-truth points (back-projected GT depth in
//    [min_depth, max_depth], voxel-down-sampled) of the views of the block and of `context_frames`
//    timestamps on either side (the views that see the region), so the work is bounded by the block
//    and not by the drive; the drive's Acc/Comp are the means over blocks.

#include <ATen/ATen.h>
#include <Eigen/Core>

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "trig/data/scene.h"

namespace trig::eval {

struct DriveEvalOptions {
  std::vector<double> rpe_lengths{25, 50, 100, 200};  // metres
  int64_t rpe_step = 1;         // first frames of the RPE sub-sequences (KITTI: every 10 at 10 Hz)
  int64_t block_frames = 10;    // timestamps per Acc/Comp block
  double voxel = 0.2;           // metres, down-sampling of the GT points of a block
  double crop_radius = 20.0;    // metres around a block's camera-0 track
  int64_t context_frames = 10;  // GT views on either side of a block that may see its region
  double min_depth = 1.0;       // metres (GT camera z)
  double max_depth = 100.0;     // metres (GT camera z)
  int64_t threads = 0;          // nearest-neighbour threads; 0 = hardware threads
  template <class V>
  void visit(V&& v) {
    v("rpe_lengths", rpe_lengths);
    v("rpe_step", rpe_step);
    v("block_frames", block_frames);
    v("voxel", voxel);
    v("crop_radius", crop_radius);
    v("context_frames", context_frames);
    v("min_depth", min_depth);
    v("max_depth", max_depth);
    v("threads", threads);
  }
  void check() const;  // trig::Error naming the field
};

struct AteResult {
  double unaligned = 0, se3 = 0, sim3 = 0;  // RMSE, metres (GT units)
  double sim3_scale = 1;                    // the scale of the Sim(3) fit
  // The Sim(3) fit's rotation and translation as [R t; 0 1] (gt ≈ R·s·pred + t); identity when unfitted.
  Eigen::Matrix4d sim3_rigid = Eigen::Matrix4d::Identity();
  int64_t poses = 0;
};
// pred, gt [N,3] camera centres (N >= 3 for the aligned forms; fewer gives NaN for them).
AteResult absolute_trajectory_error(const at::Tensor& pred_centres, const at::Tensor& gt_centres);

struct RpeResult {
  double translation_pct = 0;         // mean t_err × 100
  double rotation_deg_per_100m = 0;   // mean r_err (deg/m) × 100
  int64_t pairs = 0;                  // (i, ℓ) sub-sequences scored; 0 = the drive is shorter than every length
  std::map<double, std::pair<double, double>> per_length;  // ℓ -> (t %, deg/100 m)
};
// world_from_cam poses of one camera, in order; NaN metrics when no sub-sequence fits.
RpeResult relative_pose_error(const std::vector<Eigen::Matrix4d>& pred, const std::vector<Eigen::Matrix4d>& gt,
                              const std::vector<double>& lengths, int64_t step = 1);

struct DriveFrameResult {
  int64_t frame = 0;
  double abs_rel = 0, delta = 0;
  int64_t pixels = 0;
};

struct DriveResult {
  std::string scene, mode;
  bool metric = false;
  int64_t frames = 0, views = 0;
  AteResult ate;
  RpeResult rpe;
  double abs_rel = 0, delta = 0;  // means over timestamps
  double acc = 0, comp = 0;       // means over blocks
  int64_t blocks = 0;
  std::vector<DriveFrameResult> per_frame;
  std::map<std::string, double> stream;  // from stream_stats.json: timestamps_per_s, peak_rss_mb, seam means
  // The odometry fed in (odometry_<CAM0>.tum, prior and fused modes), scored as the output is, on
  // camera 0: beside the output's, so that an output equal to its input reads as an echo.
  // Camera 0's motion between consecutive streamed timestamps against the truth, RMS over the steps
  // (after the Sim(3) of a stream that is not metric): with the rig only, the measured σ of the
  // model edges of the drifting-odometry fusion (trig_infer --model-motion-sigma M,DEG).
  double step_rmse_m = 0, step_rmse_deg = 0;
  int64_t steps = 0;
  // The median over the steps (of ≥ 1 cm) of the predicted step length over the true one: with the rig
  // only, the calibration of trig_infer --model-length-factor; and the step RMS with the predicted
  // translations divided by it (the σ to fuse the calibrated motion with).
  double step_length_factor = 0, step_rmse_m_calibrated = 0;
  bool has_odometry = false;
  AteResult odometry_ate;  // camera-0 centres
  RpeResult odometry_rpe;
  // For the picture (drive frame, GT units): centres of camera 0, and a sample of the fused cloud.
  at::Tensor pred_track, gt_track, cloud;
  at::Tensor odometry_track;  // camera 0 by the odometry fed in (undefined without one)
};

// The fused cloud indexed once by a uniform grid of `cell` metres, so that a block's box gathers only
// the points of the cells it overlaps: the work per block is bounded by the block, not the drive.
class PointGrid {
 public:
  PointGrid(const at::Tensor& points, double cell);  // points [N,3] (stored float32)
  // The points with lo <= p <= hi on every axis, [M,3] float64 (lo, hi [3]).
  at::Tensor in_box(const at::Tensor& lo, const at::Tensor& hi) const;
  int64_t size() const { return points_.size(0); }

 private:
  at::Tensor points_;          // [N,3] float32, sorted by cell key
  std::vector<int64_t> keys_;  // sorted cell keys of points_
  double cell_;
};

// Scores the stream written under `stream_dir` (OUTPUT/<scene>: stream_stats.json, poses.jsonl,
// drive.ply, depth/) against `scene`. Errors name the file and the problem.
DriveResult evaluate_drive(const data::Scene& scene, const std::filesystem::path& stream_dir, const DriveEvalOptions& options);

// results.json, drives.csv, frames_<scene>.csv, drive.md and topdown_<scene>.png under `out`.
std::vector<std::filesystem::path> write_drive_reports(const std::filesystem::path& out, const std::vector<DriveResult>& results,
                                                       const std::string& method);

// A top-down (x–z of the drive frame, camera axes) picture: the fused cloud in grey, the ground-truth
// track in green and the predicted one in red.
void plot_topdown(const std::filesystem::path& file, const DriveResult& result);

}  // namespace trig::eval
