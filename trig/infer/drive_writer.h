#pragma once
// The writers of a streamed drive (docs/streaming.md), under OUTPUT/<scene>/, each flushed at every
// emitted timestamp so that a run killed mid-drive leaves every file readable up to the last one:
//   depth/<CAM>/<frame>.png          16-bit depth, output units × 256 (KITTI's convention), + _color.png
//   confidence/<CAM>/<frame>.png     depth confidence, 8-bit, (conf − 1) / max
//   trajectory_<CAM>.tum             world_from_cam per timestamp (drive frame; metres in prior mode)
//   odometry_<CAM0>.tum              prior and fused modes: camera 0 by the odometry that was fed in
//   poses.jsonl                      one line per view: frame, timestamp_us, camera, segment,
//                                    world_from_cam, cam_from_ref (as predicted in its segment)
//   drive.ply                        the fused cloud: per timestamp the points (of positive depth) above the confidence
//                                    quantile, kept only where their voxel is new (voxels remembered
//                                    for `voxel_memory` timestamps: the cloud in memory is bounded)
//   seams.jsonl                      one line per seam (appended): pose and depth disagreement, alignment
//   stream_stats.json                mode, units, timestamps/s, peak RSS, segments, seam count and means
//   clip_<k>.safetensors             with export_clips = T: DESIGN §7 prediction files of consecutive
//                                    T-timestamp clips, so `trig_eval --predictions OUTPUT` scores a stream
//                                    exactly as it scores clips

#include <ATen/ATen.h>
#include <c10/core/Device.h>

#include <cstdint>
#include <filesystem>
#include <string>
#include <unordered_map>
#include <vector>

#include "trig/infer/stream.h"
#include "trig/io/stream_files.h"

namespace trig::infer {

// One view's depth (16-bit and colourised) and confidence PNGs, named as trig_infer --scene has them.
void write_view_maps(const std::filesystem::path& scene_out, const std::string& camera, int64_t frame,
                     const at::Tensor& depth, const at::Tensor& depth_conf);

struct DriveWriterOptions {
  bool maps = true;            // per-view depth and confidence PNGs
  double conf_quantile = 0.5;  // drive.ply keeps the points above this quantile of each timestamp's confidence
  double voxel = 0.2;          // voxel edge (output units) of drive.ply; 0 = every confident point
  int64_t voxel_memory = 64;   // timestamps a voxel stays remembered after it was last seen
  int64_t export_clips = 0;    // T of the clip prediction files; 0 = none
  c10::Device device = c10::kCPU;  // the model's device, for its peak memory in stream_stats.json
};

class DriveWriter : public StreamSink {
 public:
  // Writes under `scene_out` (OUTPUT/<scene>).
  DriveWriter(std::filesystem::path scene_out, DriveWriterOptions options);
  void begin(const DriveInfo& info) override;
  void frame(const EmittedFrame& frame) override;
  void seam(const SeamStats& seam) override;
  void end(const StreamSummary& summary) override;

  int64_t points_written() const { return ply_.vertices(); }
  int64_t voxels_remembered() const { return static_cast<int64_t>(voxels_.size()); }

 private:
  void write_stats(bool complete, const StreamSummary* summary);
  void flush_clip();

  std::filesystem::path out_;
  DriveWriterOptions options_;
  DriveInfo info_;
  std::vector<io::AppendFile> tum_;
  io::AppendFile poses_;
  io::PlyAppender ply_;
  std::unordered_map<uint64_t, int64_t> voxels_;  // voxel key -> last timestamp index it was seen
  io::AppendFile seams_file_;  // seams.jsonl
  io::AppendFile odometry_;    // odometry_<CAM0>.tum: the odometry fed in (prior and fused modes)
  double odometry_sq_ = 0, output_sq_ = 0;  // camera-0 squared position errors against the scene's poses
  int64_t odometry_frames_ = 0;
  int64_t seam_count_ = 0, seams_failed_ = 0, seam_depth_count_ = 0;
  double seam_rotation_sum_ = 0, seam_translation_sum_ = 0, seam_depth_sum_ = 0;
  std::vector<EmittedFrame> clip_;  // the export clip being filled
  int64_t clips_written_ = 0, emitted_ = 0, last_segment_ = -1;
  double started_ = 0;  // steady-clock seconds at begin
};

}  // namespace trig::infer
