#include "trig/infer/drive_writer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "trig/core/error.h"
#include "trig/core/runtime.h"
#include "trig/core/stats.h"
#include "trig/geometry/transform.h"
#include "trig/io/colormap.h"
#include "trig/io/file.h"
#include "trig/io/geometry_files.h"
#include "trig/io/image.h"
#include "trig/io/json.h"

namespace trig::infer {
namespace fs = std::filesystem;
namespace {

double now_s() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

nlohmann::json matrix_json(const at::Tensor& m44) { return io::json_from_matrix(geometry::to_matrix4d(m44)); }

nlohmann::json matrix_json(const Eigen::Matrix4d& m) { return io::json_from_matrix(m); }

// Voxel cells packed into one key: 21 bits per axis (±2^20 cells: ±210 km at 0.2 m).
uint64_t voxel_key(int64_t x, int64_t y, int64_t z) {
  constexpr int64_t kOffset = int64_t{1} << 20, kMask = (int64_t{1} << 21) - 1;
  return (static_cast<uint64_t>((x + kOffset) & kMask) << 42) | (static_cast<uint64_t>((y + kOffset) & kMask) << 21) |
         static_cast<uint64_t>((z + kOffset) & kMask);
}

nlohmann::json seam_json(const SeamStats& s) {
  nlohmann::json j{{"segment", s.segment},
                   {"frames", s.frames},
                   {"rotation_deg", s.rotation_deg},
                   {"translation", s.translation},
                   {"depth_rel", std::isfinite(s.depth_rel) ? nlohmann::json(s.depth_rel) : nlohmann::json(nullptr)}};
  if (!s.failure.empty()) j["failure"] = s.failure;
  if (s.align_inliers >= 0) {
    j["align_inliers"] = s.align_inliers;
    j["align_rms"] = s.align_rms;
    j["align_scale"] = s.align_scale;
  }
  return j;
}

}  // namespace


void write_view_maps(const fs::path& scene_out, const std::string& camera, int64_t frame, const at::Tensor& depth,
                     const at::Tensor& depth_conf) {
  const auto dir = scene_out / "depth" / camera;
  fs::create_directories(dir);
  io::write_depth_png(dir / io::frame_file(frame, ".png"), depth);
  io::write_image(dir / io::frame_file(frame, "_color.png"), io::colorize_depth(depth));
  if (!depth_conf.defined()) return;
  const auto conf_dir = scene_out / "confidence" / camera;
  fs::create_directories(conf_dir);
  io::write_image(conf_dir / io::frame_file(frame, ".png"), (depth_conf - 1) / (depth_conf - 1).max().clamp_min(1e-6));
}

DriveWriter::DriveWriter(fs::path scene_out, DriveWriterOptions options) : out_(std::move(scene_out)), options_(options) {
  TRIG_CHECK(options_.conf_quantile >= 0 && options_.conf_quantile < 1, "", "--conf-quantile", "must be in [0, 1), got ",
             options_.conf_quantile);
  TRIG_CHECK(options_.voxel >= 0, "", "--voxel", "must be >= 0, got ", options_.voxel);
  TRIG_CHECK(options_.voxel_memory >= 1, "", "voxel_memory", "must be >= 1, got ", options_.voxel_memory);
  TRIG_CHECK(options_.export_clips >= 0, "", "--export-clips", "must be >= 0, got ", options_.export_clips);
}

void DriveWriter::begin(const DriveInfo& info) {
  info_ = info;
  started_ = now_s();
  fs::create_directories(out_);
  tum_.clear();
  for (const auto& cam : info.cameras) tum_.emplace_back(out_ / ("trajectory_" + cam + ".tum"), io::tum_header());
  poses_ = io::AppendFile(out_ / "poses.jsonl");
  seams_file_ = io::AppendFile(out_ / "seams.jsonl");
  odometry_ = io::AppendFile();  // opened at the first frame that carries the odometry
  odometry_sq_ = output_sq_ = 0;
  odometry_frames_ = 0;
  ply_ = io::PlyAppender(out_ / "drive.ply");
  write_stats(false, nullptr);
}

void DriveWriter::frame(const EmittedFrame& f) {
  const int64_t c = static_cast<int64_t>(info_.cameras.size());
  TRIG_CHECK(f.world_from_cam.size(0) == c, out_.string(), "frame", "expected ", c, " views, got ", f.world_from_cam.size(0));
  if (options_.maps)
    for (int64_t ci = 0; ci < c; ++ci)
      write_view_maps(out_, info_.cameras[ci], f.frame, f.depth[ci], f.depth_conf.defined() ? f.depth_conf[ci] : at::Tensor());
  // The odometry fed in (camera 0), and its own error against the scene's poses.
  if (f.odometry_drive_from_cam0) {
    if (!odometry_.is_open())
      odometry_ = io::AppendFile(out_ / ("odometry_" + info_.cameras[0] + ".tum"), io::tum_header());
    odometry_.append(io::tum_line({static_cast<double>(f.timestamp_us) * 1e-6, *f.odometry_drive_from_cam0}));
    odometry_sq_ += (f.odometry_drive_from_cam0->topRightCorner<3, 1>() - f.scene_drive_from_cam0.topRightCorner<3, 1>()).squaredNorm();
    output_sq_ += (geometry::to_matrix4d(f.world_from_cam[0]).topRightCorner<3, 1>() - f.scene_drive_from_cam0.topRightCorner<3, 1>())
                      .squaredNorm();
    ++odometry_frames_;
  }
  // Poses.
  std::string lines;
  for (int64_t ci = 0; ci < c; ++ci) {
    const Eigen::Matrix4d w = geometry::to_matrix4d(f.world_from_cam[ci]);
    tum_[ci].append(io::tum_line({static_cast<double>(f.timestamp_us) * 1e-6, w}));
    lines += nlohmann::json{{"frame", f.frame},
                            {"timestamp_us", f.timestamp_us},
                            {"camera", info_.cameras[ci]},
                            {"segment", f.segment},
                            {"world_from_cam", matrix_json(f.world_from_cam[ci])},
                            {"cam_from_ref", matrix_json(f.cam_from_ref[ci])}}
                 .dump() +
             "\n";
  }
  poses_.append(lines);
  // Fused cloud: confident, finite points whose voxel is new.
  auto pts = f.points.reshape({-1, 3});
  auto colors = (f.images.permute({0, 2, 3, 1}).reshape({-1, 3}) * 255).round().clamp(0, 255).to(at::kByte);
  auto keep = pts.isfinite().all(-1) & (f.depth.reshape({-1}) > 0);  // depth 0: no point (the oracle's sky)
  if (f.points_conf.defined() && options_.conf_quantile > 0) {
    const auto conf = f.points_conf.reshape({-1}).to(at::kFloat);
    const auto finite_conf = conf.masked_select(keep);
    if (finite_conf.numel() > 0) keep = keep & (conf >= static_cast<float>(trig::quantile_of(finite_conf, options_.conf_quantile)));
  }
  pts = pts.index({keep});
  colors = colors.index({keep});
  if (options_.voxel > 0 && pts.size(0) > 0) {
    // The set's bound, reserved once: no rehash later, so its memory does not depend on the drive.
    if (voxels_.bucket_count() < 16)
      voxels_.reserve(static_cast<size_t>(std::min<int64_t>(pts.size(0) * options_.voxel_memory, int64_t{1} << 22)));
    const auto cells = (pts.to(at::kDouble) / options_.voxel).floor().to(at::kLong).contiguous();
    const int64_t* cp = cells.data_ptr<int64_t>();
    std::vector<int64_t> fresh;
    for (int64_t i = 0; i < cells.size(0); ++i) {
      auto [it, inserted] = voxels_.try_emplace(voxel_key(cp[3 * i], cp[3 * i + 1], cp[3 * i + 2]), emitted_);
      if (inserted) fresh.push_back(i);
      it->second = emitted_;
    }
    const auto idx = at::tensor(fresh, at::kLong);
    pts = pts.index_select(0, idx);
    colors = colors.index_select(0, idx);
    if (emitted_ % 8 == 0)  // forget voxels not seen for voxel_memory timestamps
      for (auto it = voxels_.begin(); it != voxels_.end();)
        it = emitted_ - it->second > options_.voxel_memory ? voxels_.erase(it) : std::next(it);
  }
  ply_.append(pts, colors);
  ++emitted_;
  // Clip prediction files.
  if (options_.export_clips > 0) {
    clip_.push_back(f);
    if (static_cast<int64_t>(clip_.size()) == options_.export_clips) flush_clip();
  }
  if (f.segment != last_segment_) {
    last_segment_ = f.segment;
    write_stats(false, nullptr);
  }
}

void DriveWriter::flush_clip() {
  if (clip_.empty()) return;
  const int64_t t = static_cast<int64_t>(clip_.size());
  // Exactly the segment's own prediction where the clip is a run of one segment from its reference
  // (L ≥ N, or T dividing the segments); else re-expressed through the drive frame in its units.
  bool native = clip_.front().segment_begin == clip_.front().frame;
  for (const auto& e : clip_) native = native && e.segment == clip_.front().segment && e.scale == 1.0;
  std::vector<at::Tensor> depth, points, cam_from_ref, dconf, pconf;
  std::vector<int64_t> frames;
  const auto ref_from_world = geometry::invert_rigid(clip_.front().world_from_cam[0]);
  for (const auto& e : clip_) {
    frames.push_back(e.frame);
    depth.push_back(e.depth);
    if (native) {
      points.push_back(e.points_in_ref);
      cam_from_ref.push_back(e.cam_from_ref);
    } else {
      points.push_back(geometry::transform_points(ref_from_world, e.points.to(at::kDouble).reshape({-1, 3}))
                           .reshape(e.points.sizes())
                           .to(at::kFloat));
      cam_from_ref.push_back(at::matmul(geometry::invert_rigid(e.world_from_cam), clip_.front().world_from_cam[0]));
    }
    if (e.depth_conf.defined()) dconf.push_back(e.depth_conf);
    if (e.points_conf.defined()) pconf.push_back(e.points_conf);
  }
  ClipPrediction p;
  p.frame_index = at::tensor(frames, at::kLong);
  p.depth = at::stack(depth);
  p.points = at::stack(points);
  p.cam_from_ref = at::stack(cam_from_ref).to(at::kFloat);
  if (static_cast<int64_t>(dconf.size()) == t) p.depth_conf = at::stack(dconf);
  if (static_cast<int64_t>(pconf.size()) == t) p.points_conf = at::stack(pconf);
  write_prediction(out_ / ("clip_" + std::to_string(clips_written_++) + ".safetensors"), p);
  clip_.clear();
}

// One line per seam, appended: stream_stats.json keeps only their running means, so neither file is
// rewritten with the whole history (bytes on disk stay linear in the drive).
void DriveWriter::seam(const SeamStats& seam) {
  seams_file_.append(seam_json(seam).dump() + "\n");
  ++seam_count_;
  if (!seam.failure.empty()) ++seams_failed_;
  seam_rotation_sum_ += seam.rotation_deg;
  seam_translation_sum_ += seam.translation;
  if (std::isfinite(seam.depth_rel)) seam_depth_sum_ += seam.depth_rel, ++seam_depth_count_;
}

void DriveWriter::end(const StreamSummary& summary) {
  flush_clip();  // a last, shorter clip (as the evaluation protocol allows)
  write_stats(true, &summary);
}

void DriveWriter::write_stats(bool complete, const StreamSummary* summary) {
  const double seconds = summary ? summary->seconds : now_s() - started_;
  nlohmann::json j{{"format", "trig-stream"},
                   {"scene", info_.scene},
                   {"mode", info_.mode},
                   {"stream_mode", info_.stream_mode},
                   {"metric", info_.metric},
                   {"units", info_.metric ? "metres" : "the first segment's normalised units"},
                   {"world_frame", "drive: camera " + (info_.cameras.empty() ? std::string("0") : info_.cameras[0]) +
                                       " at the first streamed timestamp"},
                   {"world_from_drive", matrix_json(info_.world_from_drive)},
                   {"cameras", info_.cameras},
                   {"input_size", {info_.height, info_.width}},
                   {"segment_length", info_.segment_length},
                   {"overlap", info_.overlap},
                   {"segments", info_.segments},
                   {"frames_total", info_.frames},
                   {"frames_emitted", emitted_},
                   {"complete", complete},
                   {"seconds", seconds},
                   {"timestamps_per_s", seconds > 0 ? emitted_ / seconds : 0.0},
                   {"peak_rss_mb", resident_peak_mb()},
                   {"points_written", ply_.vertices()},
                   {"voxels_remembered", voxels_.size()},
                   {"seams", seam_count_},
                   {"seams_failed", seams_failed_},
                   {"seams_file", "seams.jsonl"}};
  if (info_.window >= 0) j["causal_window"] = info_.window;
  if (odometry_frames_ > 0) {
    // Against the scene's own poses: with the scene's poses fed in unchanged, the odometry's error is 0
    // and every pose number scored against them is an echo of the input.
    const double n = static_cast<double>(odometry_frames_);
    const auto& d = info_.odometry_drift;
    j["odometry"] = {{"fed", info_.simulated_drift ? "the scene's poses, drifted (--simulate-drift)" : "the scene's poses"},
                     {"stated_drift", {{"translation_pct", d.scale_pct}, {"heading_deg_per_100m", d.heading_deg_per_100m}}},
                     {"file", "odometry_" + info_.cameras[0] + ".tum"},
                     {"ate_vs_scene_m", std::sqrt(odometry_sq_ / n)},
                     {"output_ate_vs_scene_m", std::sqrt(output_sq_ / n)},
                     {"note", "camera 0, unaligned, against the scene's poses (its ground truth where the scene has exact poses)"}};
  }
  if (info_.model_length_factor != 1.0) j["model_length_factor"] = info_.model_length_factor;
  if (summary && info_.mode == "fused" && j.contains("odometry"))
    j["odometry"]["estimated_scale"] = {{"scale", summary->odometry_scale},
                                        {"sigma_log", summary->odometry_scale_sigma},
                                        {"note", "the odometry reads this times the distance, as the pose graph estimated it (1: not estimated)"}};
  if (!options_.device.is_cpu()) j["device_peak_allocated_mb"] = device_peak_allocated_mb(options_.device);
  if (summary) {
    j["predict_seconds"] = summary->predict_seconds;
    if (summary->cache_bytes > 0) j["cache_mb"] = summary->cache_bytes / 1048576.0;
    // A timestamp's latency: chunked, its segment's wall time; causal, its own.
    auto times = summary->latency_seconds;
    std::sort(times.begin(), times.end());
    auto pct = [&](double q) { return times.empty() ? 0.0 : times[std::min(times.size() - 1, static_cast<size_t>(q * (times.size() - 1) + 0.5))]; };
    j["latency_s"] = {{"p50", pct(0.5)}, {"p95", pct(0.95)}, {"max", times.empty() ? 0.0 : times.back()}};
  }
  if (seam_count_ > 0) {
    const double n = static_cast<double>(seam_count_);
    j["seam_mean"] = {{"rotation_deg", seam_rotation_sum_ / n},
                      {"translation", seam_translation_sum_ / n},
                      {"depth_rel", seam_depth_count_ ? nlohmann::json(seam_depth_sum_ / seam_depth_count_) : nlohmann::json(nullptr)}};
  }
  io::write_file_atomic(out_ / "stream_stats.json", j.dump(1) + "\n");
}

}  // namespace trig::infer
