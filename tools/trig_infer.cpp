// trig_infer: run a model
//  --tensors: on the `images` tensor of a safetensors file, writing every output under the names of the
//             golden VGGT outputs;
//  --scene:   on a prepared scene (non-overlapping clips of --frames frames, all cameras), writing per
//             clip the predictions safetensors of DESIGN §7, depth PNGs (16-bit metres x 256 and
//             colourised), confidence PNGs, a coloured PLY point cloud, poses (TUM + JSON) and optionally
//             a COLMAP text model;
//  --scene --stream: the whole drive in overlapping segments placed in one world frame, written as it
//             goes (per-view maps, per-camera TUM trajectories, poses.jsonl, a fused drive.ply,
//             stream_stats.json; docs/streaming.md).
//
//   trig_infer --config configs/model/vggt_small_golden.yaml --weights weights.safetensors \
//              --tensors inputs.safetensors --output outputs.safetensors
//   trig_infer --config configs/model/tiny.yaml --checkpoint tiny.safetensors --scene demo_out/synthetic/synth-s0-0000 \
//              --output demo_out/inference --frames 4 --colmap
//   trig_infer --config configs/train/synthetic_tiny.yaml --checkpoint runs/tiny/checkpoints/step_00000150 \
//              --scene drive/synth-s0-0000 --output drive_out --stream --segment 4 --overlap 1 [--prior full|rig|none]
//   trig_infer ... --stream --stream-mode causal: one timestamp at a time through a causal model (model.causal)
//
// Input tensors: images (B,S,3,H,W) in [0,1]; optional prior cam_from_ref (B,S,4,4, metres, view 0 =
// identity) with intrinsics (B,S,3,3). Outputs: pose_enc_iter{k}, pose_enc, depth, depth_conf,
// world_points, world_points_conf, aggregator_layer{i}, and with a prior metric_depth,
// metric_world_points, metric_pose_enc and scale.

#include <ATen/ATen.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>

#include "tools/common/cli.h"
#include "tools/common/progress.h"
#include "trig/core/compat.h"
#include "trig/core/log.h"
#include "trig/core/config.h"
#include "trig/core/runtime.h"
#include "trig/data/prepared.h"
#include "trig/data/rig_folder.h"
#include "trig/data/sampler.h"
#include "trig/core/stats.h"
#include "trig/infer/drive_writer.h"
#include "trig/infer/predict.h"
#include "trig/geometry/odometry_drift.h"
#include "trig/infer/stream.h"
#include "trig/eval/protocol.h"
#include "trig/train/distributed.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/transform.h"
#include "trig/io/colormap.h"
#include "trig/io/file.h"
#include "trig/io/geometry_files.h"
#include "trig/io/image.h"
#include "trig/io/safetensors.h"
#include "trig/model/trig_model.h"
#include "trig/model/weights.h"

namespace {

struct SceneArgs {
  int64_t frames = 4;
  int64_t height = 294, width = 518;
  trig::infer::PriorMode prior = trig::infer::PriorMode::kFull;
  double conf_quantile = 0.5;  // keep the points above this quantile of the point confidence
  double voxel = 0.0;          // metres; 0 = no down-sampling
  bool colmap = false;
  std::string points = "auto";  // auto | head | depth (infer::resolve_points)
};

using trig::io::frame_file;

// A prepared scene (scene.json) or a rig folder (rig.yaml + images/<CAMERA>/...); a prepared scene always
// has ego poses.
trig::data::RigFolderScene open_scene_folder(const std::string& scene_dir) {
  namespace fs = std::filesystem;
  if (!fs::exists(fs::path(scene_dir) / "scene.json") && fs::exists(fs::path(scene_dir) / "rig.yaml"))
    return trig::data::open_rig_folder(scene_dir);
  return {trig::data::PreparedScene::open(scene_dir), true};
}

int run_scene(trig::model::TrigModel& model, const std::string& scene_dir, const std::string& output, SceneArgs a,
              c10::Device device) {
  namespace fs = std::filesystem;
  a.points = trig::infer::resolve_points(model, a.points, "--points");
  const auto opened = open_scene_folder(scene_dir);
  const auto& scene = opened.scene;
  auto prior = a.prior;
  if (!opened.has_poses && prior == trig::infer::PriorMode::kFull) {
    spdlog::info("rig.yaml gives no ego poses: running without the pose prior (--prior rig gives the rig alone)");
    prior = trig::infer::PriorMode::kNone;
  }
  // A model without a prior encoder cannot take the poses (its outputs stay normalised).
  if (model->options().prior.type == "none") prior = trig::infer::PriorMode::kNone;
  const bool use_prior = prior != trig::infer::PriorMode::kNone;
  const auto& info = scene->info();
  trig::data::ClipOptions clip_options;
  clip_options.frames = a.frames;
  const auto clips = trig::data::enumerate_clips({scene}, clip_options);
  TRIG_CHECK(!clips.empty(), scene_dir, "frames", "the scene has ", info.frames.size(), " frames, fewer than one clip of ",
             a.frames);
  trig::data::ResizeOptions resize;
  resize.width = a.width;
  resize.height = a.height;
  const fs::path out = fs::path(output) / info.scene;
  if (!use_prior) spdlog::info("no camera prior: outputs are in the clip's normalised units, not metres");
  trig::tools::Progress progress(info.scene, static_cast<int64_t>(clips.size()));
  int64_t views_done = 0;
  for (size_t k = 0; k < clips.size(); ++k) {
    const auto t0 = std::chrono::steady_clock::now();
    const auto clip = trig::data::load_clip(*scene, clips[k], resize);
    const int64_t t = clip.frames(), c = clip.cameras(), h = a.height, w = a.width;
    // Metric when the prior is given; cameras re-expressed in the predicted view 0 (trig/infer/predict.h).
    const auto pred = trig::infer::predict_clip(model, clip, prior, a.points, device);
    const auto& depth = pred.depth;
    const auto& points = pred.points;
    const auto& depth_conf = pred.depth_conf;
    const auto& points_conf = pred.points_conf;
    const auto cam_from_ref = pred.cam_from_ref.to(at::kDouble);
    const std::string stem = "clip_" + std::to_string(k);
    fs::create_directories(out);
    trig::io::save_safetensors(out / (stem + ".safetensors"),
                               {{"frame_index", pred.frame_index},
                                {"depth", depth},
                                {"points", points},
                                {"cam_from_ref", pred.cam_from_ref},
                                {"depth_conf", depth_conf},
                                {"points_conf", points_conf}},
                               {{"scene", info.scene}, {"metric", use_prior ? "true" : "false"}, {"points", a.points}});
    // Per view: depth (16-bit and colourised) and confidence.
    for (int64_t ti = 0; ti < t; ++ti)
      for (int64_t ci = 0; ci < c; ++ci)
        trig::infer::write_view_maps(out, clip.camera_names[ci], clips[k].frames[ti], depth[ti][ci], depth_conf[ti][ci]);
    // Point cloud in the clip's reference camera frame: confidence-filtered, coloured by the images.
    auto flat_points = points.reshape({-1, 3});
    auto flat_conf = points_conf.reshape({-1});
    auto colors = (clip.images.permute({0, 1, 3, 4, 2}).reshape({-1, 3}) * 255).round().to(at::kByte);
    const auto threshold = static_cast<float>(trig::quantile_of(flat_conf, a.conf_quantile));
    const auto keep = (flat_conf >= threshold) & flat_points.isfinite().all(-1);
    flat_points = flat_points.index({keep});
    colors = colors.index({keep});
    if (a.voxel > 0) {
      const auto idx = trig::geometry::voxel_downsample_indices(flat_points, a.voxel);
      flat_points = flat_points.index_select(0, idx);
      colors = colors.index_select(0, idx);
    }
    trig::io::write_ply(out / (stem + ".ply"), flat_points, colors);
    // Poses: the reference camera frame is the clip's world.
    std::vector<trig::io::TimedPose> trajectory;
    nlohmann::json poses = nlohmann::json::array();
    trig::io::ColmapModel colmap;
    for (int64_t ti = 0; ti < t; ++ti) {
      for (int64_t ci = 0; ci < c; ++ci) {
        const Eigen::Matrix4d cam_from_world = trig::geometry::to_matrix4d(cam_from_ref[ti][ci]);
        const Eigen::Matrix4d world_from_cam = trig::geometry::invert_rigid(cam_from_world);
        if (ci == 0) trajectory.push_back({clip.timestamps_us[ti] * 1e-6, world_from_cam});
        nlohmann::json m = nlohmann::json::array();
        for (int i = 0; i < 4; ++i) m.push_back({cam_from_world(i, 0), cam_from_world(i, 1), cam_from_world(i, 2), cam_from_world(i, 3)});
        poses.push_back({{"frame_index", clips[k].frames[ti]}, {"camera", clip.camera_names[ci]}, {"cam_from_ref", m}});
        // COLMAP cameras carry the scene's calibration (K of the model input); poses are predicted.
        const auto kk = clip.intrinsics[ti][ci];
        colmap.cameras.push_back({ti * c + ci + 1, w, h, kk[0][0].item<double>(), kk[1][1].item<double>(),
                                  kk[0][2].item<double>(), kk[1][2].item<double>()});
        colmap.images.push_back({ti * c + ci + 1, ti * c + ci + 1, clip.camera_names[ci] + "/" + frame_file(clips[k].frames[ti], ".jpg"),
                                 cam_from_world});
      }
    }
    trig::io::write_tum_trajectory(out / (stem + "_" + clip.camera_names[0] + ".tum"), trajectory);
    trig::io::write_file_atomic(out / (stem + "_poses.json"),
                                nlohmann::json{{"scene", info.scene}, {"metric", use_prior}, {"views", poses}}.dump(1) + "\n");
    if (a.colmap) {
      colmap.points = flat_points;
      colmap.colors = colors;
      trig::io::write_colmap_text(out / "colmap" / stem, colmap);
    }
    spdlog::debug("[{}/{}] {} frames {}..{}: {} views, {} points, {:.1f} s", k + 1, clips.size(), info.scene,
                  clips[k].frames.front(), clips[k].frames.back(), t * c, flat_points.size(0),
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    views_done += t * c;
    progress.update(static_cast<int64_t>(k + 1), views_done);
  }
  spdlog::info("wrote {} clip(s) to {}", clips.size(), out.string());
  return 0;
}

struct StreamArgs {
  trig::infer::StreamOptions stream;
  trig::infer::DriveWriterOptions writer;
  std::string points = "auto";
  bool bf16 = false;
  std::string mode = "chunked";  // --stream-mode
};

// --stream: the chunked or causal stream over a whole drive (trig/infer/stream.h), written as it goes.
int run_drive(trig::model::TrigModel& model, const std::string& scene_dir, const std::string& output, StreamArgs a,
              c10::Device device) {
  namespace fs = std::filesystem;
  const auto opened = open_scene_folder(scene_dir);
  const auto& scene = opened.scene;
  using trig::infer::PriorMode;
  TRIG_CHECK(opened.has_poses || a.stream.prior != PriorMode::kFull, (fs::path(scene_dir) / "rig.yaml").string(), "--prior",
             "the rig folder gives no ego poses (no frames: in rig.yaml), which the full prior places the "
             "segments with; add them or stream with --prior rig or --prior none");
  a.points = trig::infer::resolve_points(model, a.points, "--points");
  const bool causal = a.mode == "causal";
  std::unique_ptr<trig::infer::SegmentPredictor> chunked;
  std::unique_ptr<trig::infer::StepPredictor> stepper;
  if (causal) {
    stepper = std::make_unique<trig::infer::CausalModelPredictor>(model, a.points, device, a.bf16);
  } else {
    chunked = std::make_unique<trig::infer::ModelPredictor>(model, a.points, device, a.bf16);
  }
  a.writer.device = device;
  trig::reset_device_peak_allocated(device);
  if (a.stream.prior != PriorMode::kNone && model->options().prior.type == "none") {
    spdlog::warn("the model has no prior encoder (model.prior.type: none): streaming in aligned mode");
    a.stream.prior = PriorMode::kNone;
  }
  const auto frames_total = static_cast<int64_t>(scene->info().frames.size());
  const auto plan = causal ? trig::infer::plan_causal_segments(frames_total, a.stream)
                           : trig::infer::plan_segments(frames_total, a.stream);
  const fs::path out = fs::path(output) / scene->info().scene;
  const char* how = a.stream.fuses_odometry() ? " (metres; the model's motion with the rig alone, fused with the drifting ego poses)"
                    : a.stream.prior == PriorMode::kFull ? " (metres, placed by the ego poses)"
                    : a.stream.prior == PriorMode::kRig
                        ? (causal ? " (metres through the rig; segments chained by the predicted ego poses)"
                                  : " (metres through the rig; segments chained by SE(3) on their overlaps)")
                        : " (segments chained by Sim(3) on their overlaps)";
  spdlog::info("{}: {} timestamps in {} {} segment(s) of {} (overlap {}){}, prior {}{}", scene->info().scene,
               plan.back().end - plan.front().begin, plan.size(), a.mode, a.stream.segment, a.stream.overlap_or_default(),
               causal ? ", window K = " + std::to_string(model->options().causal.window) : std::string(),
               trig::infer::prior_mode_name(a.stream.prior), how);
  trig::infer::DriveWriter writer(out, a.writer);
  trig::infer::StreamSummary summary;
  if (causal) {
    trig::tools::Progress progress(scene->info().scene, plan.back().end - plan.front().begin, "timestamps");
    const int64_t views = static_cast<int64_t>(a.stream.cameras.empty() ? scene->info().cameras.size() : a.stream.cameras.size());
    summary = trig::infer::run_causal_stream(*scene, *stepper, a.stream, {&writer},
                                             [&](int64_t done, int64_t) { progress.update(done, done * views); });
  } else {
    trig::tools::Progress progress(scene->info().scene, static_cast<int64_t>(plan.size()), "segments");
    const int64_t views_per_segment = a.stream.segment * static_cast<int64_t>(scene->info().cameras.size());
    summary = trig::infer::run_stream(*scene, *chunked, a.stream, {&writer},
                                      [&](int64_t done, int64_t) { progress.update(done, done * views_per_segment); });
  }
  double rot = 0, trans = 0;
  for (const auto& s : summary.seams) rot += s.rotation_deg, trans += s.translation;
  const double n = std::max<double>(1, summary.seams.size());
  spdlog::info("{} timestamps in {:.1f} s ({:.2f} timestamps/s), peak RSS {:.0f} MB, {} points in drive.ply; "
               "mean seam disagreement {:.3f} deg, {:.3f} {}",
               summary.frames_emitted, summary.seconds, summary.frames_emitted / std::max(summary.seconds, 1e-9),
               summary.peak_rss_mb, writer.points_written(), rot / n, trans / n, summary.info.metric ? "m" : "units");
  spdlog::info("wrote the drive to {}", out.string());
  return 0;
}

// Which part of a data-set run this process takes: every N-th scene from k.
struct Shard {
  int64_t index = 0, count = 1;
};

// --shard k/N, else the launcher's RANK / WORLD_SIZE (or SLURM_PROCID / SLURM_NTASKS), as trig_train
// reads them; errors name the option or the variable.
Shard shard_of(const std::string& text) {
  Shard s;
  if (text.empty()) {
    const auto env = trig::train::DistributedEnv::from_environment();
    s.index = env.rank;
    s.count = env.world_size;
    return s;
  }
  const auto slash = text.find('/');
  char* end = nullptr;
  const std::string k = slash == std::string::npos ? "" : text.substr(0, slash), n = slash == std::string::npos ? "" : text.substr(slash + 1);
  TRIG_CHECK(!k.empty() && !n.empty() && k.find_first_not_of("0123456789") == std::string::npos &&
                 n.find_first_not_of("0123456789") == std::string::npos,
             "", "--shard", "expected k/N (this process takes every N-th scene from the k-th, 0 <= k < N), got '", text, "'");
  s.index = std::strtoll(k.c_str(), &end, 10);
  s.count = std::strtoll(n.c_str(), &end, 10);
  TRIG_CHECK(s.count >= 1 && s.index < s.count, "", "--shard", "k/N needs 0 <= k < N, got ", text);
  return s;
}

// The scene folders of a data-set run: every folder under `root` with a scene.json or rig.yaml, by
// name, or those a split list names (in its order); errors name the root or the split file.
std::vector<std::filesystem::path> dataset_scenes(const std::string& root, const std::string& split) {
  namespace fs = std::filesystem;
  std::error_code ec;
  TRIG_CHECK(fs::is_directory(root, ec), root, "--scenes", "not a folder");
  auto is_scene = [](const fs::path& d) { return fs::exists(d / "scene.json") || fs::exists(d / "rig.yaml"); };
  std::vector<fs::path> out;
  if (!split.empty()) {
    for (const auto& name : trig::eval::read_split_list(split)) {
      const auto dir = fs::path(root) / name;
      TRIG_CHECK(is_scene(dir), split, name, "scene listed in the split is not a scene folder under ", root,
                 " (no scene.json or rig.yaml)");
      out.push_back(dir);
    }
    TRIG_CHECK(!out.empty(), split, "--split", "the split list names no scene");
    return out;
  }
  for (const auto& e : fs::directory_iterator(root))
    if (e.is_directory() && is_scene(e.path())) out.push_back(e.path());
  std::sort(out.begin(), out.end());
  TRIG_CHECK(!out.empty(), root, "--scenes", "holds no scene folder (a folder with scene.json or rig.yaml)");
  return out;
}

// --stream --scenes ROOT: every scene of the run that falls to this shard, each into OUTPUT/<scene>/
// with done.json written last (atomically). A rerun skips the scenes whose done.json exists and redoes
// the others; a scene that fails is logged and the run goes on. Returns the number of failed scenes.
int64_t run_dataset(trig::model::TrigModel& model, const std::vector<std::filesystem::path>& all, const Shard& shard,
                    const std::string& output, const StreamArgs& a, c10::Device device) {
  namespace fs = std::filesystem;
  std::vector<fs::path> mine;
  for (size_t i = static_cast<size_t>(shard.index); i < all.size(); i += static_cast<size_t>(shard.count)) mine.push_back(all[i]);
  spdlog::info("data set: {} scene(s), shard {}/{} takes {}", all.size(), shard.index, shard.count, mine.size());
  int64_t failed = 0, skipped = 0, done = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (size_t i = 0; i < mine.size(); ++i) {
    const auto& dir = mine[i];
    const auto ts = std::chrono::steady_clock::now();
    try {
      const auto name = open_scene_folder(dir.string()).scene->info().scene;
      const auto marker = fs::path(output) / name / "done.json";
      if (fs::exists(marker)) {
        ++skipped;
        spdlog::info("{}: done already ({}), skipped", name, marker.string());
      } else {
        fs::remove_all(fs::path(output) / name);  // a partial run of it: start over
        run_drive(model, dir.string(), output, a, device);
        const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - ts).count();
        trig::io::write_file_atomic(marker, nlohmann::json{{"scene", name}, {"source", dir.string()}, {"seconds", seconds},
                                                           {"shard", {shard.index, shard.count}}}
                                                .dump() +
                                                "\n");
        ++done;
      }
    } catch (const std::exception& e) {
      ++failed;
      spdlog::error("{}: failed: {}", dir.string(), e.what());
    }
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double rate = s > 0 ? (done + failed) / s : 0;
    const double left = static_cast<double>(mine.size() - i - 1);
    spdlog::info("data set: {}/{} scenes ({} streamed, {} skipped as done, {} failed), {:.3f} scenes/s, ETA {:.0f} s", i + 1,
                 mine.size(), done, skipped, failed, rate, rate > 0 ? left / rate : 0.0);
  }
  if (failed > 0) spdlog::error("data set: {} of {} scene(s) failed (their errors above); rerun to retry them", failed, mine.size());
  return failed;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Run a TRIG model on tensors from a safetensors file", "trig_infer"};
  trig::tools::CommonArgs common;
  trig::tools::add_common_options(app, common);
  std::string config_path, weights, tensors, output;
  std::vector<std::string> overrides;
  int64_t frames = 0;
  bool all_layers = true;
  app.add_option("--config", config_path, "Model config (YAML with a model: section)")->required();
  app.add_option("--set", overrides, "Override a config key (repeatable)");
  std::string scene_dir;
  SceneArgs scene_args;
  bool no_prior = false;
  bool bf16 = false;
  app.add_option("--weights,--checkpoint", weights, "Model weights (.safetensors, .pt or .pth)")->required();
  auto* tensors_opt = app.add_option("--tensors", tensors, "Input safetensors with `images` (B,S,3,H,W)");
  auto* scene_opt = app.add_option("--scene", scene_dir, "A prepared scene folder (scene.json) or a rig folder (rig.yaml)");
  tensors_opt->excludes(scene_opt);
  std::string scenes_root, split_file, shard_text;
  auto* scenes_opt = app.add_option("--scenes", scenes_root,
                                    "--stream over a data set: every scene folder under ROOT (or --split's), each into "
                                    "OUTPUT/<scene>/, resumable, sharded (docs/streaming.md, \"Data sets\")");
  scenes_opt->excludes(scene_opt);
  scenes_opt->excludes(tensors_opt);
  app.add_option("--split", split_file, "--scenes: a split list (scene folder names, one per line)");
  app.add_option("--shard", shard_text,
                 "--scenes: k/N, this process takes every N-th scene from the k-th (default: RANK/WORLD_SIZE or "
                 "SLURM_PROCID/SLURM_NTASKS, else 0/1)");
  app.add_option("--output", output, "Output safetensors (--tensors) or folder (--scene)")->required();
  app.add_option("--height", scene_args.height, "--scene: model input height (multiple of 14)");
  app.add_option("--width", scene_args.width, "--scene: model input width (multiple of 14)");
  app.add_flag("--no-prior", no_prior, "Deprecated spelling of --prior none (normalised output)");
  std::string prior_name = "full";
  app.add_option("--prior", prior_name,
                 "--scene: the pose prior: full (rig + ego trajectory), rig (the rig only: metric, the model estimates "
                 "the ego motion), none")
      ->check(CLI::IsMember({"full", "rig", "none"}));
  app.add_option("--conf-quantile", scene_args.conf_quantile, "--scene: keep points above this confidence quantile");
  app.add_option("--voxel", scene_args.voxel, "--scene: voxel size (m) for down-sampling the point cloud (0 = off)");
  app.add_option("--points", scene_args.points,
                 "--scene / --stream: point map from the point head or from depth + predicted cameras (auto: the head "
                 "where the model has one)")
      ->check(CLI::IsMember({"auto", "head", "depth"}));
  app.add_flag("--colmap", scene_args.colmap, "--scene: also write a COLMAP text model per clip");
  app.add_option("--frames", frames, "T: timestamps per clip (--tensors: S = T·C time-major, default S; --scene: default 4)");
  app.add_flag("--bf16", bf16, "--tensors / --stream on CUDA: run the forward under bf16 autocast (outputs are written as float32)");
  app.add_option("--all-layers", all_layers, "Also write every aggregator layer (aggregator_layer{i})");
  bool stream = false, no_maps = false;
  StreamArgs stream_args;
  int64_t segment = 0, overlap = -1;
  auto* voxel_opt = app.get_option("--voxel");
  app.add_flag("--stream", stream, "--scene: stream the whole drive in overlapping segments into one world frame (docs/streaming.md)");
  app.add_option("--segment", segment, "--stream: L, timestamps per segment (default: the config's data.clip.frames, else 4)");
  app.add_option("--overlap", overlap, "--stream: O, timestamps shared by consecutive segments (default max(1, L/4))");
  app.add_option("--start", stream_args.stream.start, "--stream: first scene frame");
  app.add_option("--max-frames", stream_args.stream.max_frames, "--stream: timestamps to stream (0 = to the end)");
  app.add_option("--export-clips", stream_args.writer.export_clips,
                 "--stream: also write clip_<k>.safetensors of T timestamps each (trig_eval --predictions)");
  app.add_option("--voxel-memory", stream_args.writer.voxel_memory, "--stream: timestamps a drive.ply voxel is remembered");
  app.add_flag("--no-maps", no_maps, "--stream: no per-view depth and confidence PNGs");
  std::string odometry_drift, model_sigma;
  app.add_option("--odometry-drift", odometry_drift,
                 "--stream: PCT,DEG, how far the scene's ego poses may drift (translation in % of distance, heading in "
                 "degrees per 100 m; default 0,0: exact). With a drift, the model's own motion (rig prior) is fused with "
                 "the odometry in a pose graph (docs/streaming.md)");
  app.add_flag("--simulate-drift", stream_args.stream.simulate_drift,
               "--stream: first drift the scene's (exact) poses by --odometry-drift, to measure the fusion");
  app.add_option("--drift-seed", stream_args.stream.odometry_drift.seed, "--simulate-drift: the seed of the drift's signs");
  app.add_option("--model-motion-sigma", model_sigma,
                 "--odometry-drift: M,DEG, the model's error per timestamp of relative motion (default 0.05,0.1)");
  app.add_option("--fusion-window", stream_args.stream.fusion_window, "--odometry-drift: timestamps the pose graph re-optimises");
  app.add_flag("--estimate-odometry-scale", stream_args.stream.estimate_odometry_scale,
               "--odometry-drift: estimate the scale the odometry reads in the pose graph (its prior the stated PCT), "
               "for a model whose own motion is unbiased (see --model-length-factor)");
  app.add_option("--model-length-factor", stream_args.stream.model_length_factor,
                 "--prior rig or --odometry-drift: the model's ego-motion length over the true one, measured by trig_eval "
                 "--drive on a validation drive streamed with --prior rig; its motion is divided by it (default 1)");
  app.add_option("--stream-mode", stream_args.mode,
                 "--stream: chunked (overlapping segments through the batch model) or causal (one timestamp at a time "
                 "through a causal model's step path; docs/streaming.md)")
      ->check(CLI::IsMember({"chunked", "causal"}));
  return trig::tools::run_tool(app, common, argc, argv, [&](c10::Device device) {
    // A data-set run under a launcher: one GPU per process, the one of its LOCAL_RANK (as trig_train).
    if (!scenes_root.empty() && device.is_cuda()) {
      const auto env = trig::train::DistributedEnv::from_environment();
      if (env.distributed()) device = c10::Device(c10::kCUDA, static_cast<c10::DeviceIndex>(env.local_rank));
    }
    const auto config = trig::Config::load(config_path, overrides);
    const auto options = trig::read_options<trig::model::ModelOptions>(config, "model");
    trig::model::TrigModel model(options);
    trig::model::load_state_dict(*model, trig::model::read_weights(weights), weights);
    model->eval();
    model->to(device);
    TRIG_CHECK(!stream || !scene_dir.empty() || !scenes_root.empty(), "", "--stream", "--stream needs --scene DIR or --scenes ROOT");
    TRIG_CHECK(scenes_root.empty() || stream, "", "--scenes", "a data-set run streams each scene: add --stream");
    for (const char* opt : {"--split", "--shard"})
      TRIG_CHECK(app.count(opt) == 0 || !scenes_root.empty(), "", opt, opt, " is an option of --scenes ROOT");
    TRIG_CHECK(!no_prior || app.count("--prior") == 0 || prior_name == "none", "", "--no-prior",
               "--no-prior contradicts --prior ", prior_name);
    if (no_prior) spdlog::warn("--no-prior is --prior none: one spelling per mode; --no-prior will go");
    const auto prior_mode = no_prior ? trig::infer::PriorMode::kNone : trig::infer::parse_prior_mode(prior_name);
    for (const char* opt : {"--segment", "--overlap", "--start", "--max-frames", "--export-clips", "--voxel-memory", "--no-maps",
                            "--stream-mode", "--odometry-drift", "--simulate-drift", "--drift-seed", "--model-motion-sigma",
                            "--fusion-window", "--model-length-factor", "--estimate-odometry-scale"})
      TRIG_CHECK(stream || app.count(opt) == 0, "", "--stream", opt, " is an option of --stream; add --stream");
    if (stream) {
      // The segment length and input size default to the config's clip when it has a data: section.
      stream_args.stream.segment = 4;
      if (app.count("--segment") > 0) {
        stream_args.stream.segment = segment;  // checked by plan_segments, which names --segment
      } else if (config.has("data.clip.frames")) {
        stream_args.stream.segment = config.at("data.clip.frames").as<int64_t>();
      }
      stream_args.stream.overlap = overlap;
      stream_args.stream.prior = prior_mode;
      if (!odometry_drift.empty()) {
        const auto seed = stream_args.stream.odometry_drift.seed;
        stream_args.stream.odometry_drift = trig::geometry::parse_odometry_drift(odometry_drift);
        stream_args.stream.odometry_drift.seed = seed;
      }
      if (!model_sigma.empty()) {
        const auto sigma = trig::geometry::parse_odometry_drift(model_sigma, "--model-motion-sigma");
        stream_args.stream.model_sigma_m = sigma.scale_pct;
        stream_args.stream.model_sigma_deg = sigma.heading_deg_per_100m;
      }
      stream_args.stream.resize.height = scene_args.height;
      stream_args.stream.resize.width = scene_args.width;
      if (app.count("--height") == 0 && config.has("data.resize.height"))
        stream_args.stream.resize.height = config.at("data.resize.height").as<int64_t>();
      if (app.count("--width") == 0 && config.has("data.resize.width"))
        stream_args.stream.resize.width = config.at("data.resize.width").as<int64_t>();
      stream_args.points = scene_args.points;
      stream_args.writer.conf_quantile = scene_args.conf_quantile;
      stream_args.writer.voxel = voxel_opt->count() > 0 ? scene_args.voxel : 0.2;
      stream_args.writer.maps = !no_maps;
      stream_args.bf16 = bf16;
      if (!scenes_root.empty()) {
        const auto shard = shard_of(shard_text);
        const auto scenes = dataset_scenes(scenes_root, split_file);
        // The exit status counts the failed scenes (capped: a status is one byte).
        return static_cast<int>(std::min<int64_t>(run_dataset(model, scenes, shard, output, stream_args, device), 100));
      }
      return run_drive(model, scene_dir, output, stream_args, device);
    }
    if (!scene_dir.empty()) {
      scene_args.frames = frames > 0 ? frames : 4;
      scene_args.prior = prior_mode;
      return run_scene(model, scene_dir, output, scene_args, device);
    }
    TRIG_CHECK(!tensors.empty(), "", "trig_infer", "give --tensors FILE or --scene DIR");
    const auto in = trig::io::SafetensorsFile::open(tensors);
    const auto images = in.tensor("images").to(device, at::kFloat);
    TRIG_CHECK(images.dim() == 5, tensors, "images", "expected (B,S,3,H,W), got ", images.sizes());
    const int64_t s = images.size(1);
    const int64_t t = frames > 0 ? frames : s;
    std::optional<trig::model::PriorInputs> prior;
    if (in.has("cam_from_ref")) {
      TRIG_CHECK(in.has("intrinsics"), tensors, "intrinsics", "a prior needs intrinsics next to cam_from_ref");
      prior = trig::model::PriorInputs{in.tensor("cam_from_ref").to(device, at::kFloat), in.tensor("intrinsics").to(device, at::kFloat)};
    }
    TRIG_CHECK(!bf16 || device.is_cuda(), "", "--bf16", "bf16 autocast needs --device cuda");
    at::NoGradGuard no_grad;
    const auto t0 = std::chrono::steady_clock::now();
    auto out = [&] {
      const trig::compat::CudaAutocastGuard autocast(bf16);
      return model->forward(images, t, prior, all_layers);
    }();
    spdlog::info("forward of {} views at {}x{}: {:.2f} s", s, images.size(3), images.size(4),
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    trig::io::NamedTensors result;
    for (size_t k = 0; k < out.pose_enc_list.size(); ++k) result.emplace_back("pose_enc_iter" + std::to_string(k), out.pose_enc_list[k]);
    if (out.pose_enc.defined()) result.emplace_back("pose_enc", out.pose_enc);
    if (out.depth.defined()) {
      result.emplace_back("depth", out.depth);
      result.emplace_back("depth_conf", out.depth_conf);
    }
    if (out.world_points.defined()) {
      result.emplace_back("world_points", out.world_points);
      result.emplace_back("world_points_conf", out.world_points_conf);
    }
    for (size_t i = 0; i < out.aggregator_layers.size(); ++i) {
      if (out.aggregator_layers[i].defined()) result.emplace_back("aggregator_layer" + std::to_string(i), out.aggregator_layers[i]);
    }
    if (out.metric) {
      result.emplace_back("scale", out.scale);
      if (out.depth.defined()) result.emplace_back("metric_depth", out.metric_depth());
      if (out.world_points.defined()) result.emplace_back("metric_world_points", out.metric_world_points());
      if (out.pose_enc.defined()) result.emplace_back("metric_pose_enc", out.metric_pose_enc());
    } else {
      spdlog::info("no camera prior given: outputs are in the clip's normalised units, not metres");
    }
    for (auto& [name, tensor] : result) tensor = tensor.to(c10::kCPU, at::kFloat);
    trig::io::save_safetensors(output, result, {{"model", options.name}});
    spdlog::info("wrote {} tensors to {}", result.size(), output);
    return 0;
  });
}
