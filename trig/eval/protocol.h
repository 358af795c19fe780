#pragma once
// The benchmark protocol (DESIGN §7; reference/related_work.md §3.6, DVGT's tools/eval.py):
//  - a benchmark is a dataset (reader type + root) and a split list (scene names, one a line);
//  - each scene is cut into non-overlapping clips of `clip_frames` frames (the last one may be
//    shorter, down to one frame), all cameras;
//  - predictions (points in the clip's reference camera frame, camera-z depth, cam_from_ref) are moved
//    to the first-frame ego frame with the ground-truth rig extrinsic of camera 0
//    (ego0_from_ref = ego_from_cam[0], since the reference is camera 0 at frame 0), re-expressed in
//    RDF axes (x right, y down, z forward, DESIGN §4.2) — ego frames are FLU in every dataset;
//  - valid pixel = GT depth ≥ min_depth and GT ego ray depth (distance from the frame's ego origin)
//    < max_ray_depth;
//  - per image (t, c): Acc/Comp between predicted and GT points at the same valid pixels, averaged
//    over the clip's images; per clip: Abs Rel / δ<1.25 on ego ray depth pooled over the clip's valid
//    pixels (the predicted camera-z depth back-projected with the GT intrinsics and moved with the GT
//    rig); pose AUC over all pairs i < j of the clip's frames having > min_pose_pixels valid pixels,
//    on ego poses ego_t_from_ref = ego_from_cam[0]·cam_from_ref[t][0] (a clip with < 2 such frames is
//    NaN for pose);
//  - clip → scene: mean weighted by clip length over the clips whose metric is finite (a NaN clip is
//    reported and excluded, unlike DVGT where one NaN clip drops the whole scene); scene → dataset:
//    mean over the scenes with a finite value.
//  - alignment: none for metric models; `sim3` fits one Umeyama Sim(3) per clip on all valid points
//    (prediction → GT, reference frame), applied to the points, its scale to the depth. Pose AUC is
//    invariant to a Sim(3) of the world (relative rotations unchanged, translations scaled), so poses
//    are not aligned.

#include <ATen/ATen.h>

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "trig/data/sampler.h"
#include "trig/data/scene.h"
#include "trig/data/transforms.h"
#include "trig/infer/prediction.h"

namespace trig::eval {

// The `eval:` section of a benchmark config (configs/eval/*.yaml).
struct EvalOptions {
  std::string benchmark = "synthetic";  // name used in reports
  std::string type = "prepared";        // reader type (data::open_scenes)
  std::string root;                     // dataset root; relative paths are under --data-root
  std::string split;                    // split list file (one scene name per line, '#' comments); "" = all
  int64_t max_scenes = 0;               // 0 = all
  int64_t clip_frames = 16;             // frames per clip (non-overlapping)
  int64_t frame_stride = 1;             // scene frames between clip frames (scenes are at 2 Hz)
  std::vector<std::string> cameras;     // empty = all
  std::string align = "none";           // none | sim3
  double min_depth = 1.0;               // metres (GT camera-z depth)
  double max_ray_depth = 100.0;         // metres (GT ego ray depth)
  int64_t min_pose_pixels = 100;        // valid GT pixels a frame needs to take part in pose pairs
  std::vector<int64_t> auc_thresholds{5, 10, 15, 30};  // degrees
  bool use_prior = true;                // --checkpoint: feed the GT rig/trajectory as the pose prior
  bool prior_trajectory = true;         // --checkpoint: false = the rig only (trig_eval --prior rig)
  std::string points = "auto";          // --checkpoint: auto | head | depth (depth + cameras; infer::resolve_points)
  int64_t threads = 0;                  // nearest-neighbour threads; 0 = hardware threads
  data::ResizeOptions resize;           // --checkpoint: the model input size
  // Not a config key: the pose prior the scored predictions were made with, set by trig_eval —
  // "full" (rig + ego trajectory), "rig", "none", or "" (saved predictions: not known). With "full" the
  // prior's own pose metrics (prior_auc@τ, ...) are scored beside the model's, so an echo of the
  // input reads as one.
  std::string prior_fed;
  template <class V>
  void visit(V&& v) {
    v("benchmark", benchmark);
    v("type", type);
    v("root", root);
    v("split", split);
    v("max_scenes", max_scenes);
    v("clip_frames", clip_frames);
    v("frame_stride", frame_stride);
    v("cameras", cameras);
    v("align", align);
    v("min_depth", min_depth);
    v("max_ray_depth", max_ray_depth);
    v("min_pose_pixels", min_pose_pixels);
    v("auc_thresholds", auc_thresholds);
    v("use_prior", use_prior);
    v("prior_trajectory", prior_trajectory);
    v("points", points);
    v("threads", threads);
    v("resize", resize);
  }
  void check() const;  // trig::Error naming the field
};

// Metric names in report order: acc, comp, abs_rel, delta_1.25, auc@τ…, rra@τmax, rta@τmax, and with
// a trajectory prior fed in (prior_fed "full") the same pose metrics of that prior: prior_auc@τ…,
// prior_rra@τmax, prior_rta@τmax.
std::vector<std::string> metric_names(const EvalOptions& options);
// The pose metrics alone (auc@τ…, rra@τmax, rta@τmax).
std::vector<std::string> pose_metric_names(const EvalOptions& options);
// Whether the prior's own pose metrics are scored.
bool scores_prior(const EvalOptions& options);
// Whether a larger value is better (for table arrows).
bool higher_is_better(const std::string& metric);

// What infer/ predicts for a clip (DESIGN §7's on-disk format, trig/infer/prediction.h).
using infer::ClipPrediction;

// Non-overlapping clips of a scene: starts clip_frames·frame_stride apart, the last clip shorter when
// the scene does not divide evenly.
std::vector<data::ClipRef> evaluation_clips(const data::Scene& scene, const EvalOptions& options, int64_t scene_index = 0);

// Scene names of a split list file: one per line, '#' starts a comment, blank lines ignored.
std::vector<std::string> read_split_list(const std::filesystem::path& file);

// The benchmark's scenes: data::open_scenes on root (under data_root when relative) with the split
// list applied by scene name (a listed scene that is missing is a trig::Error naming the split file).
std::vector<data::ScenePtr> open_benchmark_scenes(const EvalOptions& options, const std::filesystem::path& data_root);

struct ClipResult {
  std::string scene;
  int64_t clip = 0;    // index within the scene
  int64_t frames = 0;  // T (the scene weight)
  std::map<std::string, double> metrics;
  std::string invalid;                 // why the whole clip is NaN ("" = valid)
  std::vector<double> pair_errors;     // max(RRA, RTA) per frame pair, degrees
  std::vector<double> image_accuracy;  // per-image Acc (metres)
  int64_t images = 0, valid_pixels = 0;
};

// Scores one clip. `gt` is the clip as data::load_clip gives it at the prediction's H×W; shapes that
// disagree with it are a trig::Error naming `source`.
// `prior_cam_from_ref` [T,C,4,4]: the poses fed to the model as its prior, scored as prior_* metrics
// by the same pose protocol (exactly 100 for a ground-truth prior); required when scores_prior().
ClipResult evaluate_clip(const data::Clip& gt, const ClipPrediction& prediction, const EvalOptions& options,
                         const std::string& source = "", const at::Tensor& prior_cam_from_ref = {});

struct SceneResult {
  std::string scene;
  int64_t clips = 0, frames = 0;
  std::map<std::string, double> metrics;  // clip-length-weighted means over finite clip values
};

struct BenchmarkResult {
  std::string benchmark, dataset, align;
  std::vector<ClipResult> clips;
  std::vector<SceneResult> scenes;
  std::map<std::string, double> metrics;  // mean over scenes with a finite value
  std::vector<std::string> nan_clips;     // "scene/clip_k: metric(s) — reason"
  int64_t views = 0;
  double seconds = 0;
};

// clip → scene → dataset aggregation (see the header comment).
BenchmarkResult aggregate(const std::string& benchmark, const std::vector<ClipResult>& clips,
                          const EvalOptions& options);

}  // namespace trig::eval
