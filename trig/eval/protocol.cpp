#include "trig/eval/protocol.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>

#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/eval/metrics.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/transform.h"
#include "trig/geometry/umeyama.h"
#include "trig/io/file.h"
#include "trig/io/safetensors.h"

namespace trig::eval {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string shape_string(const at::Tensor& t) {
  std::ostringstream os;
  os << t.sizes();
  return os.str();
}

}  // namespace

std::vector<std::string> read_split_list(const std::filesystem::path& file) {
  const std::string text = io::read_file(file);
  std::vector<std::string> names;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    const auto hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    const auto b = line.find_first_not_of(" \t\r");
    if (b == std::string::npos) continue;
    const auto e = line.find_last_not_of(" \t\r");
    names.push_back(line.substr(b, e - b + 1));
  }
  return names;
}


void EvalOptions::check() const {
  check_choice(align, {"none", "sim3"}, "align");
  check_choice(points, {"auto", "head", "depth"}, "points");
  TRIG_CHECK(clip_frames >= 1, "", "clip_frames", "must be >= 1, got ", clip_frames);
  TRIG_CHECK(frame_stride >= 1, "", "frame_stride", "must be >= 1, got ", frame_stride);
  TRIG_CHECK(min_depth >= 0, "", "min_depth", "must be >= 0, got ", min_depth);
  TRIG_CHECK(max_ray_depth > min_depth, "", "max_ray_depth", "must be > min_depth, got ", max_ray_depth);
  TRIG_CHECK(min_pose_pixels >= 0, "", "min_pose_pixels", "must be >= 0");
  TRIG_CHECK(!auc_thresholds.empty(), "", "auc_thresholds", "must not be empty");
  for (auto t : auc_thresholds) TRIG_CHECK(t >= 1 && t <= 180, "", "auc_thresholds", "must be in [1, 180], got ", t);
}

std::vector<std::string> pose_metric_names(const EvalOptions& options) {
  std::vector<std::string> names;
  for (auto t : options.auc_thresholds) names.push_back("auc@" + std::to_string(t));
  const auto tmax = *std::max_element(options.auc_thresholds.begin(), options.auc_thresholds.end());
  names.push_back("rra@" + std::to_string(tmax));
  names.push_back("rta@" + std::to_string(tmax));
  // The AUC scores directions only; these see the ego motion's length (metric predictions).
  names.push_back("ego_t_m");
  names.push_back("ego_len_pct");
  return names;
}

bool scores_prior(const EvalOptions& options) { return options.prior_fed == "full"; }

std::vector<std::string> metric_names(const EvalOptions& options) {
  std::vector<std::string> names{"acc", "comp", "abs_rel", "delta_1.25"};
  const auto pose = pose_metric_names(options);
  names.insert(names.end(), pose.begin(), pose.end());
  if (scores_prior(options))
    for (const auto& n : pose) names.push_back("prior_" + n);
  return names;
}

bool higher_is_better(const std::string& metric) {
  const auto base = metric.rfind("prior_", 0) == 0 ? metric.substr(6) : metric;
  return !(base == "acc" || base == "comp" || base == "abs_rel" || base == "ego_t_m" || base == "ego_len_pct");
}

std::vector<data::ClipRef> evaluation_clips(const data::Scene& scene, const EvalOptions& options, int64_t scene_index) {
  data::ClipOptions copt;
  copt.cameras = options.cameras;
  const auto cameras = data::select_cameras(scene, copt);
  const int64_t n = static_cast<int64_t>(scene.info().frames.size());
  const int64_t span = options.clip_frames * options.frame_stride;
  std::vector<data::ClipRef> clips;
  for (int64_t start = 0; start < n; start += span) {
    data::ClipRef ref;
    ref.scene = scene_index;
    ref.cameras = cameras;
    for (int64_t k = 0; k < options.clip_frames && start + k * options.frame_stride < n; ++k)
      ref.frames.push_back(start + k * options.frame_stride);
    clips.push_back(std::move(ref));
  }
  return clips;
}

std::vector<data::ScenePtr> open_benchmark_scenes(const EvalOptions& options, const std::filesystem::path& data_root) {
  std::filesystem::path root = options.root;
  if (root.empty()) root = data_root;
  else if (root.is_relative() && !data_root.empty()) root = data_root / root;
  data::ReaderOptions ro;
  ro.type = options.type;
  ro.root = root.string();
  ro.max_scenes = 0;
  std::vector<std::string> wanted;
  if (!options.split.empty()) {
    TRIG_CHECK(std::filesystem::is_regular_file(options.split), options.split, "split",
               "split list not found (one scene name per line)");
    wanted = read_split_list(options.split);
    TRIG_CHECK(!wanted.empty(), options.split, "split", "the split list names no scene");
    if (options.type != "prepared") ro.split = options.split;  // native readers filter themselves too
  }
  auto scenes = data::open_scenes(ro);
  if (!wanted.empty()) {
    std::map<std::string, data::ScenePtr> by_name;
    for (const auto& s : scenes) by_name[s->info().scene] = s;
    std::vector<data::ScenePtr> picked;
    for (const auto& name : wanted) {
      const auto it = by_name.find(name);
      TRIG_CHECK(it != by_name.end(), options.split, name, "scene listed in the split is not under ", root.string());
      picked.push_back(it->second);
    }
    scenes = std::move(picked);
  }
  if (options.max_scenes > 0 && static_cast<int64_t>(scenes.size()) > options.max_scenes) scenes.resize(options.max_scenes);
  return scenes;
}

namespace {

// The protocol's pose metrics of cam_from_ref [T,C,4,4] against the ground truth, over the frames
// with enough valid pixels, into metrics[prefix + name].
void score_poses(const at::Tensor& cam_from_ref, const at::Tensor& gt_cam_from_ref, const at::Tensor& ego_from_cam,
                 const std::vector<int64_t>& frames, const EvalOptions& options, const std::string& prefix,
                 std::map<std::string, double>& metrics, std::vector<double>* pair_errors) {
  if (frames.size() < 2) return;
  const auto rdf_ego0 = at::matmul(geometry::rdf_from_flu(), ego_from_cam[0]);
  const auto pred_ego = at::matmul(rdf_ego0, cam_from_ref.to(at::kDouble).select(1, 0));  // [T,4,4]
  const auto gt_ego = at::matmul(rdf_ego0, gt_cam_from_ref.select(1, 0));
  const auto errors = relative_pose_errors(pred_ego, gt_ego, frames);
  const auto max_deg = errors.max_deg();
  for (auto tau : options.auc_thresholds) metrics[prefix + "auc@" + std::to_string(tau)] = pose_auc(max_deg, tau);
  const auto tmax = *std::max_element(options.auc_thresholds.begin(), options.auc_thresholds.end());
  metrics[prefix + "rra@" + std::to_string(tmax)] = accuracy_below(errors.rotation_deg, static_cast<double>(tmax));
  metrics[prefix + "rta@" + std::to_string(tmax)] = accuracy_below(errors.translation_deg, static_cast<double>(tmax));
  if (pair_errors) *pair_errors = max_deg;
  // The relative ego translation of each pair (metres): the mean error vector length, and the mean
  // length error in % of the true length over the pairs that move.
  double vector_error = 0, length_error = 0;
  int64_t moving = 0;
  for (size_t k = 0; k < errors.size(); ++k) {
    vector_error += errors.translation_error[k];
    const double gt_length = errors.gt_translation[k];
    if (gt_length > 1e-6) {
      length_error += std::abs(errors.pred_translation[k] - gt_length) / gt_length;
      ++moving;
    }
  }
  const auto pairs = static_cast<int64_t>(errors.size());
  metrics[prefix + "ego_t_m"] = pairs > 0 ? vector_error / static_cast<double>(pairs) : kNaN;
  metrics[prefix + "ego_len_pct"] = moving > 0 ? 100.0 * length_error / static_cast<double>(moving) : kNaN;
}

}  // namespace

ClipResult evaluate_clip(const data::Clip& gt, const ClipPrediction& pred, const EvalOptions& options,
                         const std::string& source, const at::Tensor& prior_cam_from_ref) {
  ClipResult r;
  r.scene = gt.scene;
  const int64_t T = gt.depth.size(0), C = gt.depth.size(1), H = gt.depth.size(2), W = gt.depth.size(3);
  r.frames = T;
  r.images = T * C;
  for (const auto& name : metric_names(options)) r.metrics[name] = kNaN;
  TRIG_CHECK(pred.depth.sizes() == gt.depth.sizes(), source, "depth", "prediction is ", shape_string(pred.depth),
             " but the ground-truth clip is ", shape_string(gt.depth));
  TRIG_CHECK(pred.points.dim() == 5 && pred.points.size(4) == 3 && pred.points.sizes().slice(0, 4) == gt.depth.sizes(),
             source, "points", "prediction is ", shape_string(pred.points), ", expected (", T, ",", C, ",", H, ",", W, ",3)");
  TRIG_CHECK(pred.cam_from_ref.dim() == 4 && pred.cam_from_ref.size(0) == T && pred.cam_from_ref.size(1) == C, source,
             "cam_from_ref", "prediction is ", shape_string(pred.cam_from_ref), ", expected (", T, ",", C, ",4,4)");
  for (const auto& [name, t] : {std::pair<const char*, const at::Tensor*>{"depth", &pred.depth},
                                {"points", &pred.points},
                                {"cam_from_ref", &pred.cam_from_ref}}) {
    if (!at::isfinite(*t).all().item<bool>()) {
      r.invalid = std::string("non-finite values in ") + name;
      return r;
    }
  }

  // ---- ground truth ------------------------------------------------------------------------------
  const auto K = gt.intrinsics.to(at::kDouble);                      // [T,C,3,3]
  const auto ego_from_cam = gt.ego_from_cam.to(at::kDouble);         // [C,4,4]
  const auto gt_cam_from_ref = data::cam_from_ref(gt).to(at::kDouble);  // [T,C,4,4]
  const auto gt_depth = gt.depth.to(at::kDouble);
  const auto gt_cam = geometry::points_in_cam_from_depth(gt_depth, K).view({T, C, H * W, 3});
  const auto ego_c = ego_from_cam.unsqueeze(0).expand({T, C, 4, 4});
  const auto gt_ray = geometry::ray_depth(geometry::transform_points(ego_c, gt_cam));  // [T,C,HW] ego ray depth
  const auto valid = (gt_depth.view({T, C, H * W}) >= options.min_depth) & (gt_ray < options.max_ray_depth) &
                     (gt_depth.view({T, C, H * W}) > 0);
  r.valid_pixels = valid.sum().item<int64_t>();

  // The evaluation frame: first-frame ego, RDF axes; ego0_from_ref = ego_from_cam[0] (GT rig of camera 0).
  const auto eval_from_ref = at::matmul(geometry::rdf_from_flu(), ego_from_cam[0]);
  const auto gt_ref_from_cam = geometry::invert_rigid(gt_cam_from_ref);
  const auto gt_pts = geometry::transform_points(at::matmul(eval_from_ref, gt_ref_from_cam), gt_cam);  // [T,C,HW,3]
  auto pred_ref = pred.points.to(at::kDouble).reshape({T, C, H * W, 3});
  auto pred_depth = pred.depth.to(at::kDouble);

  if (options.align == "sim3" && r.valid_pixels >= 3) {
    const auto m = valid.reshape({-1});
    const auto src = pred_ref.reshape({-1, 3}).index({m});
    const auto dst = geometry::transform_points(gt_ref_from_cam, gt_cam).reshape({-1, 3}).index({m});
    try {
      const auto sim = geometry::umeyama_alignment(src, dst);
      pred_ref = sim.apply(pred_ref);
      pred_depth = pred_depth * sim.scale;
    } catch (const c10::Error& e) {
      r.invalid = std::string("Sim(3) alignment failed: ") + e.what_without_backtrace();
      return r;
    }
  }
  const auto pred_pts = geometry::transform_points(eval_from_ref, pred_ref);  // [T,C,HW,3]

  // ---- Acc / Comp per image -----------------------------------------------------------------------
  double acc_sum = 0, comp_sum = 0;
  int64_t images = 0;
  const int threads = static_cast<int>(options.threads);
  for (int64_t t = 0; t < T; ++t) {
    for (int64_t c = 0; c < C; ++c) {
      const auto m = valid[t][c];
      if (m.sum().item<int64_t>() == 0) continue;
      const auto p = pred_pts[t][c].index({m});
      const auto g = gt_pts[t][c].index({m});
      const auto ac = accuracy_completeness(p, g, threads);
      acc_sum += ac.accuracy;
      comp_sum += ac.completeness;
      r.image_accuracy.push_back(ac.accuracy);
      ++images;
    }
  }
  if (images > 0) {
    r.metrics["acc"] = acc_sum / static_cast<double>(images);
    r.metrics["comp"] = comp_sum / static_cast<double>(images);
  }

  // ---- depth: ego ray depth pooled over the clip --------------------------------------------------
  const auto pred_cam = geometry::points_in_cam_from_depth(pred_depth, K).view({T, C, H * W, 3});
  const auto pred_ray = geometry::ray_depth(geometry::transform_points(ego_c, pred_cam));
  const auto dm = depth_metrics(pred_ray, gt_ray, valid);
  r.metrics["abs_rel"] = dm.abs_rel;
  r.metrics["delta_1.25"] = dm.delta;

  // ---- pose: ego poses (ego_t_from_ref in RDF) over frame pairs -----------------------------------
  std::vector<int64_t> frames;
  const auto per_frame = valid.sum({1, 2});
  for (int64_t t = 0; t < T; ++t)
    if (per_frame[t].item<int64_t>() > options.min_pose_pixels) frames.push_back(t);
  score_poses(pred.cam_from_ref, gt_cam_from_ref, ego_from_cam, frames, options, "", r.metrics, &r.pair_errors);
  if (scores_prior(options)) {
    TRIG_CHECK(prior_cam_from_ref.defined() && prior_cam_from_ref.sizes() == pred.cam_from_ref.sizes(), source, "prior",
               "the prior fed in is needed to score it: expected [", T, ",", C, ",4,4]");
    score_poses(prior_cam_from_ref, gt_cam_from_ref, ego_from_cam, frames, options, "prior_", r.metrics, nullptr);
  }
  return r;
}

BenchmarkResult aggregate(const std::string& benchmark, const std::vector<ClipResult>& clips, const EvalOptions& options) {
  BenchmarkResult out;
  out.benchmark = benchmark;
  out.align = options.align;
  out.clips = clips;
  const auto names = metric_names(options);
  std::vector<std::string> order;
  std::map<std::string, std::vector<const ClipResult*>> by_scene;
  for (const auto& c : clips) {
    if (!by_scene.count(c.scene)) order.push_back(c.scene);
    by_scene[c.scene].push_back(&c);
    out.views += c.images;
    std::vector<std::string> nan;
    for (const auto& n : names)
      if (!std::isfinite(c.metrics.at(n))) nan.push_back(n);
    if (!nan.empty()) {
      std::string line = c.scene + "/clip_" + std::to_string(c.clip) + ": ";
      for (size_t i = 0; i < nan.size(); ++i) line += (i ? "," : "") + nan[i];
      line += " NaN";
      if (!c.invalid.empty()) line += " (" + c.invalid + ")";
      else if (c.frames < 2) line += " (single-frame clip)";
      out.nan_clips.push_back(line);
    }
  }
  for (const auto& scene : order) {
    SceneResult s;
    s.scene = scene;
    for (const auto* c : by_scene[scene]) {
      ++s.clips;
      s.frames += c->frames;
    }
    for (const auto& n : names) {
      double sum = 0, weight = 0;
      for (const auto* c : by_scene[scene]) {
        const double v = c->metrics.at(n);
        if (!std::isfinite(v)) continue;  // reported above, excluded here
        sum += v * static_cast<double>(c->frames);
        weight += static_cast<double>(c->frames);
      }
      s.metrics[n] = weight > 0 ? sum / weight : kNaN;
    }
    out.scenes.push_back(std::move(s));
  }
  for (const auto& n : names) {
    double sum = 0;
    int64_t count = 0;
    for (const auto& s : out.scenes) {
      if (!std::isfinite(s.metrics.at(n))) continue;
      sum += s.metrics.at(n);
      ++count;
    }
    out.metrics[n] = count > 0 ? sum / static_cast<double>(count) : kNaN;
  }
  return out;
}

}  // namespace trig::eval
