#pragma once
// The options of a stream over a drive and its segments (trig/infer/stream.h has the stream itself):
// L timestamps a segment, O shared by consecutive ones; chunked segments start L − O apart and the
// last one ends at the drive's end; causal segments re-anchor every L − O timestamps.

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "trig/data/transforms.h"
#include "trig/geometry/odometry_drift.h"
#include "trig/infer/predict.h"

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
  // The model's own ego motion, calibrated (rig-only and fused modes): its predicted length over the
  // true one, as trig_eval --drive measures it on a validation drive streamed with --prior rig. Every
  // timestamp's predicted motion from the segment's reference is divided by it (the timestamp moved
  // rigidly, its depth unchanged). 1 = as predicted.
  double model_length_factor = 1.0;
  // Fused mode: put the odometry's scale into the pose graph's state (its prior the stated PCT), so the
  // model's motion corrects a scale bias. Only for a model whose own length is unbiased (calibrated by
  // model_length_factor where it is off by a constant factor): a biased one moves the scale to its bias.
  bool estimate_odometry_scale = false;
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

// The causal segments of a drive: a_k = start + k·(L − O), each [a_k, a_k + L) with the last one
// running to the drive's end; emit_begin = a_k + O (a_0 for the first).
std::vector<Segment> plan_causal_segments(int64_t scene_frames, const StreamOptions& options);

}  // namespace trig::infer
