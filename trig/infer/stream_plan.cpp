#include "trig/infer/stream_plan.h"

#include <cmath>

#include "trig/core/error.h"

namespace trig::infer {

void StreamOptions::check() const {
  TRIG_CHECK(segment >= 2, "", "--segment", "a segment needs at least 2 timestamps, got ", segment);
  const int64_t o = overlap_or_default();
  TRIG_CHECK(o >= 1 && o < segment, "", "--overlap", "must be in [1, --segment - 1] = [1, ", segment - 1, "], got ", o);
  TRIG_CHECK(start >= 0, "", "--start", "must be >= 0, got ", start);
  TRIG_CHECK(max_frames >= 0, "", "--max-frames", "must be >= 0 (0 = to the end), got ", max_frames);
  TRIG_CHECK(align_iterations >= 1, "", "align_iterations", "must be >= 1, got ", align_iterations);
  TRIG_CHECK(odometry_drift.scale_pct >= 0 && odometry_drift.heading_deg_per_100m >= 0, "", "--odometry-drift",
             "must be >= 0, got ", odometry_drift.scale_pct, ",", odometry_drift.heading_deg_per_100m);
  TRIG_CHECK(!simulate_drift || fuses_odometry(), "", "--simulate-drift", "needs a drift: give --odometry-drift PCT,DEG");
  TRIG_CHECK(model_length_factor > 0 && std::isfinite(model_length_factor), "", "--model-length-factor",
             "must be > 0, got ", model_length_factor);
  TRIG_CHECK(model_length_factor == 1.0 || fuses_odometry() || prior == PriorMode::kRig, "", "--model-length-factor",
             "calibrates the model's own motion: it needs --prior rig or --odometry-drift PCT,DEG (with --prior ",
             prior == PriorMode::kFull ? "full the motion is the odometry's" : "none the stream's scale is its own", ")");
  TRIG_CHECK(!estimate_odometry_scale || odometry_drift.scale_pct > 0, "", "--estimate-odometry-scale",
             "needs a translation drift to estimate: give --odometry-drift PCT,DEG with PCT > 0");
  if (fuses_odometry()) {
    TRIG_CHECK(prior == PriorMode::kFull, "", "--odometry-drift",
               "fuses the scene's ego poses with the model's motion: it needs --prior full (the default), not --prior ",
               prior == PriorMode::kRig ? "rig" : "none");
    TRIG_CHECK(model_sigma_m > 0 && model_sigma_deg > 0, "", "--model-motion-sigma", "must be > 0, got ", model_sigma_m, ",",
               model_sigma_deg);
    TRIG_CHECK(fusion_window >= segment, "", "--fusion-window", "must be >= --segment (", segment, "), got ", fusion_window);
  }
}

namespace {

// The end of the streamed part of a drive (the options checked).
int64_t stream_stop(int64_t scene_frames, const StreamOptions& options) {
  options.check();
  TRIG_CHECK(options.start < scene_frames, "", "--start", "the drive has ", scene_frames, " timestamps; --start ",
             options.start, " is past its end");
  return options.max_frames > 0 ? std::min(scene_frames, options.start + options.max_frames) : scene_frames;
}

}  // namespace

std::vector<Segment> plan_segments(int64_t scene_frames, const StreamOptions& options) {
  const int64_t stop = stream_stop(scene_frames, options);
  const int64_t n = stop - options.start, l = options.segment, stride = l - options.overlap_or_default();
  TRIG_CHECK(n >= l, "", "--segment", "the drive has ", n, " timestamps from --start ", options.start,
             " (--max-frames ", options.max_frames, "), fewer than one segment of ", l, "; give --segment <= ", n);
  std::vector<Segment> out;
  for (int64_t b = options.start;; b += stride) {
    Segment s;
    s.begin = std::min(b, stop - l);
    s.end = s.begin + l;
    s.emit_begin = out.empty() ? s.begin : out.back().end;
    out.push_back(s);
    if (s.end >= stop) break;
  }
  return out;
}

std::vector<Segment> plan_causal_segments(int64_t scene_frames, const StreamOptions& options) {
  const int64_t stop = stream_stop(scene_frames, options);
  const int64_t l = options.segment, o = options.overlap_or_default();
  // At most two segments are live (the newer one warms up while the older one emits): with O > L/2 a
  // third would start before the oldest retires, and its warm-up frames would be gone.
  TRIG_CHECK(2 * o <= l, "", "--overlap", "the causal stream needs --overlap <= --segment / 2 = ", l / 2, ", got ", o);
  std::vector<Segment> out;
  for (int64_t b = options.start;; b += l - o) {
    Segment s;
    s.begin = b;
    s.end = std::min(b + l, stop);
    s.emit_begin = out.empty() ? b : b + o;
    out.push_back(s);
    if (s.end >= stop) break;
  }
  return out;
}

}  // namespace trig::infer
