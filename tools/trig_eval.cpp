// trig_eval: score a model (or saved predictions) with the paper's benchmark protocol (DESIGN §7, §7b).
//
//   trig_eval --config configs/model/tiny.yaml --checkpoint weights.safetensors --benchmark kitti,nuscenes
//             --data-root /data/prepared [--output eval_out]
//   trig_eval --predictions preds/ --data-root /data/prepared/nuscenes [--output eval_out]
//   trig_eval --drive drive_out --benchmark synthetic_drive --data-root data/drive [--output eval_out]
//
// --benchmark NAME is configs/eval/NAME.yaml (or a YAML file path) with an `eval:` section; its root
// is resolved under --data-root. --predictions DIR holds <scene>/clip_<k>.safetensors (DESIGN §7's
// format); the ground truth comes from the prepared scenes under --data-root (an optional --config
// gives the `eval:` section). Outputs under --output: results.json, results.csv, scenes.csv,
// clips.csv, results.md and PNG plots. --drive DIR scores `trig_infer --stream` outputs (DIR/<scene>/ or one
// scene's folder) as whole drives (trig/eval/drive.h): results.json, drives.csv, drive.md,
// frames_<scene>.csv and topdown_<scene>.png.

#include <ATen/ATen.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <regex>
#include <set>

#include "tools/common/cli.h"
#include "tools/common/progress.h"
#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/core/log.h"
#include "trig/data/loader.h"
#include "trig/infer/predict.h"
#include "trig/eval/drive.h"
#include "trig/eval/protocol.h"
#include "trig/eval/report.h"
#include "trig/model/trig_model.h"
#include "trig/model/weights.h"

namespace fs = std::filesystem;
using namespace trig;

namespace {

using tools::Progress;

// The data set a benchmark scored, as its scenes name it ("synthetic", "nuscenes", ...), so that the
// report names the right ground truth; the reader type when the scenes disagree.
std::string dataset_name(const std::set<std::string>& scene_datasets, const std::string& reader_type) {
  return scene_datasets.size() == 1 && !scene_datasets.begin()->empty() ? *scene_datasets.begin() : reader_type;
}

fs::path benchmark_file(const std::string& name) {
  if (fs::is_regular_file(name)) return name;
  const fs::path p = fs::path("configs/eval") / (name + ".yaml");
  TRIG_CHECK(fs::is_regular_file(p), p.string(), "--benchmark", "unknown benchmark '", name,
             "' (expected configs/eval/<name>.yaml relative to the working directory, or a YAML file)");
  return p;
}

std::vector<std::string> split_commas(const std::string& s) {
  std::vector<std::string> out;
  size_t b = 0;
  while (b <= s.size()) {
    const auto e = s.find(',', b);
    const auto part = s.substr(b, e == std::string::npos ? std::string::npos : e - b);
    if (!part.empty()) out.push_back(part);
    if (e == std::string::npos) break;
    b = e + 1;
  }
  return out;
}

// --drive: scores each trig_infer --stream output under `drive` (or `drive` itself) against its scene
// under data_root, and writes the drive reports to `output`.
void score_drives(const std::string& drive, const Config& cfg, const std::string& data_root, const std::string& output,
                  const std::string& method) {
  eval::EvalOptions options;
  if (cfg.has("eval")) options = read_options<eval::EvalOptions>(cfg, "eval");
  eval::DriveEvalOptions drive_options;
  if (cfg.has("drive")) drive_options = read_options<eval::DriveEvalOptions>(cfg, "drive");
  drive_options.check();
  const auto scenes = eval::open_benchmark_scenes(options, data_root);
  std::map<std::string, data::ScenePtr> by_name;
  for (const auto& s : scenes) by_name[s->info().scene] = s;
  TRIG_CHECK(fs::is_directory(drive), drive, "--drive", "not a folder");
  std::vector<fs::path> dirs;
  if (fs::exists(fs::path(drive) / "stream_stats.json")) {
    dirs.push_back(drive);
  } else {
    for (const auto& d : fs::directory_iterator(drive))
      if (d.is_directory() && fs::exists(d.path() / "stream_stats.json")) dirs.push_back(d.path());
  }
  std::sort(dirs.begin(), dirs.end());
  TRIG_CHECK(!dirs.empty(), drive, "--drive", "no stream output (a folder with stream_stats.json) here or one level below");
  std::vector<eval::DriveResult> results;
  for (const auto& d : dirs) {
    const auto name = d.lexically_normal().filename().string().empty() ? d.lexically_normal().parent_path().filename().string()
                                                                       : d.lexically_normal().filename().string();
    const auto sc = by_name.find(name);
    TRIG_CHECK(sc != by_name.end(), d.string(), "scene", "no ground-truth scene '", name, "' under ", data_root);
    spdlog::info("{}: scoring the drive in {}", name, d.string());
    auto r = eval::evaluate_drive(*sc->second, d, drive_options);
    // Lengths in metres for a metric stream, else in its own units (u) before the Sim(3).
    const char* unit = r.metric ? "m" : "u";
    spdlog::info("{} (prior {}, {} timestamps): ATE {:.3f} {} (SE3 {:.3f} {}, Sim3 {:.3f} m), RPE {:.2f} % {:.2f} deg/100m, "
                 "Abs Rel {:.3f}, d<1.25 {:.1f} %, Acc {:.2f} m, Comp {:.2f} m",
                 name, r.mode, r.frames, r.ate.unaligned, unit, r.ate.se3, unit, r.ate.sim3, r.rpe.translation_pct,
                 r.rpe.rotation_deg_per_100m, r.abs_rel, 100 * r.delta, r.acc, r.comp);
    if (r.mode == "rig" && r.steps > 0)
      spdlog::info("{}: the model's own motion per timestamp is off by {:.3f} m and {:.3f} deg (RMS over {} steps) and "
                   "{:.3f}x the true length (median); divided by it, {:.3f} m. The calibration to give trig_infer on other "
                   "drives: --model-length-factor {:.4f} --model-motion-sigma {:.3f},{:.3f}",
                   name, r.step_rmse_m, r.step_rmse_deg, r.steps, r.step_length_factor, r.step_rmse_m_calibrated,
                   r.step_length_factor, r.step_rmse_m_calibrated, r.step_rmse_deg);
    results.push_back(std::move(r));
  }
  const auto files = eval::write_drive_reports(output, results, method.empty() ? fs::path(drive).lexically_normal().filename().string() : method);
  spdlog::info("wrote {} report files to {}", files.size(), output);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Evaluate TRIG (or saved predictions) on the benchmark protocol", "trig_eval"};
  tools::CommonArgs common;
  tools::add_common_options(app, common);
  std::string config_path, checkpoint, benchmarks, data_root, output = "eval_out", predictions, align, save_predictions, method;
  std::vector<std::string> overrides;
  int64_t max_clips = 0;
  app.add_option("--config", config_path, "Model config (model: section; an eval: section overrides the benchmark's)");
  app.add_option("--set", overrides, "Override a config key (repeatable)");
  app.add_option("--checkpoint", checkpoint, "Model weights (.safetensors, .pt, .pth)");
  app.add_option("--benchmark", benchmarks, "Benchmark name(s), comma-separated (configs/eval/<name>.yaml)");
  app.add_option("--predictions", predictions, "Score saved predictions: DIR/<scene>/clip_<k>.safetensors");
  app.add_option("--data-root", data_root, "Root of the (prepared) datasets")->required();
  app.add_option("--output", output, "Output folder for the reports");
  app.add_option("--align", align, "Override eval.align: none | sim3")->check(CLI::IsMember({"none", "sim3"}));
  std::string prior_name;
  app.add_option("--prior", prior_name,
                 "--checkpoint: the pose prior fed to the model: full (rig + ego trajectory; eval.use_prior), rig (the rig "
                 "only: metric, the model estimates the ego motion), none")
      ->check(CLI::IsMember({"full", "rig", "none"}));
  app.add_option("--save-predictions", save_predictions, "--checkpoint: also write the predictions to DIR");
  app.add_option("--max-clips", max_clips, "Evaluate at most N clips per benchmark (0 = all; smoke tests)");
  std::string drive;
  app.add_option("--drive", drive, "Score trig_infer --stream outputs as whole drives: DIR/<scene>/stream_stats.json");
  app.add_option("--method", method, "Row label in the tables (default: the model name, or the predictions folder)");
  return tools::run_tool(app, common, argc, argv, [&](c10::Device device) {
    const bool from_predictions = !predictions.empty();
    std::optional<Config> config;
    if (!config_path.empty()) config = Config::load(config_path, overrides);
    if (!drive.empty()) {
      TRIG_CHECK(predictions.empty() && checkpoint.empty(), "", "--drive", "--drive scores saved streams: give it without "
                 "--checkpoint and --predictions");
      // The eval: and drive: sections: of --benchmark's file, then of --config.
      const Config cfg = !benchmarks.empty() ? Config::load(benchmark_file(benchmarks).string(), overrides)
                                             : (config ? *config : Config::from_string("{}", "defaults"));
      score_drives(drive, cfg, data_root, output, method);
      return 0;
    }
    TRIG_CHECK(from_predictions != !checkpoint.empty(), "", "--checkpoint",
               "give exactly one of --checkpoint (with --config and --benchmark), --predictions or --drive");
    std::vector<eval::BenchmarkResult> results;
    eval::EvalOptions report_options;
    eval::ReportOptions report;

    if (from_predictions) {
      eval::EvalOptions options;
      if (config && config->has("eval")) options = read_options<eval::EvalOptions>(*config, "eval");
      if (!align.empty()) options.align = align;
      options.check();
      if (options.benchmark == "synthetic" && !config) options.benchmark = fs::path(data_root).filename().string();
      report.method = method.empty() ? fs::path(predictions).lexically_normal().filename().string() : method;
      report.source = predictions;
      // Ground-truth scenes by name.
      const auto scenes = eval::open_benchmark_scenes(options, data_root);
      std::map<std::string, data::ScenePtr> by_name;
      for (const auto& s : scenes) by_name[s->info().scene] = s;
      struct Item {
        fs::path file;
        std::string scene;
        int64_t clip;
      };
      std::vector<Item> items;
      TRIG_CHECK(fs::is_directory(predictions), predictions, "--predictions", "not a folder");
      const std::regex clip_name("clip_([0-9]+)\\.safetensors");
      for (const auto& sd : fs::directory_iterator(predictions)) {
        if (!sd.is_directory()) continue;
        for (const auto& f : fs::directory_iterator(sd.path())) {
          std::smatch m;
          const std::string fname = f.path().filename().string();
          if (std::regex_match(fname, m, clip_name)) items.push_back({f.path(), sd.path().filename().string(), std::stoll(m[1])});
        }
      }
      std::sort(items.begin(), items.end(), [](const Item& a, const Item& b) { return std::tie(a.scene, a.clip) < std::tie(b.scene, b.clip); });
      TRIG_CHECK(!items.empty(), predictions, "--predictions", "no <scene>/clip_<k>.safetensors files");
      if (max_clips > 0 && static_cast<int64_t>(items.size()) > max_clips) items.resize(max_clips);
      Progress bar(options.benchmark, static_cast<int64_t>(items.size()));
      std::vector<eval::ClipResult> clips;
      std::set<std::string> datasets;
      int64_t views = 0;
      for (size_t i = 0; i < items.size(); ++i) {
        const auto& it = items[i];
        const auto sc = by_name.find(it.scene);
        TRIG_CHECK(sc != by_name.end(), it.file.string(), "scene", "no ground-truth scene '", it.scene, "' under ", data_root);
        const auto pred = infer::read_prediction(it.file);
        const auto& scene = *sc->second;
        datasets.insert(scene.info().dataset);
        data::ClipRef ref;
        ref.frames.assign(pred.frame_index.data_ptr<int64_t>(), pred.frame_index.data_ptr<int64_t>() + pred.frame_index.numel());
        for (auto f : ref.frames)
          TRIG_CHECK(f >= 0 && f < static_cast<int64_t>(scene.info().frames.size()), it.file.string(), "frame_index",
                     "frame ", f, " is not in scene ", it.scene);
        data::ClipOptions copt;
        copt.cameras = options.cameras;
        ref.cameras = data::select_cameras(scene, copt);
        data::ResizeOptions resize = options.resize;
        resize.height = pred.depth.size(2);
        resize.width = pred.depth.size(3);
        const auto gt = data::load_clip(scene, ref, resize);
        auto r = eval::evaluate_clip(gt, pred, options, it.file.string());
        r.clip = it.clip;
        views += r.images;
        clips.push_back(std::move(r));
        bar.update(static_cast<int64_t>(i + 1), views);
      }
      auto b = eval::aggregate(options.benchmark, clips, options);
      b.dataset = dataset_name(datasets, options.type);
      b.seconds = bar.seconds();
      results.push_back(std::move(b));
      report_options = options;
    } else {
      TRIG_CHECK(config.has_value(), "", "--config", "--checkpoint needs --config (the model: section)");
      TRIG_CHECK(!benchmarks.empty(), "", "--benchmark", "--checkpoint needs --benchmark NAME[,NAME]");
      const auto model_options = read_options<model::ModelOptions>(*config, "model");
      model::TrigModel net(model_options);
      model::load_state_dict(*net, model::read_weights(checkpoint), checkpoint);
      net->eval();
      net->to(device);
      at::NoGradGuard no_grad;
      report.method = method.empty() ? model_options.name : method;
      report.source = checkpoint;
      for (const auto& name : split_commas(benchmarks)) {
        const auto file = benchmark_file(name);
        auto bench_cfg = Config::load(file.string());
        auto options = read_options<eval::EvalOptions>(bench_cfg, "eval");
        if (config->has("eval")) {  // the model config's eval: keys override the benchmark's
          Config merged = Config::load(file.string());
          for (const auto& kv : config->at("eval")) {
            YAML::Emitter e;
            e << YAML::Flow << kv.second;
            merged.set("eval." + kv.first.as<std::string>() + "=" + e.c_str());
          }
          options = read_options<eval::EvalOptions>(merged, "eval");
        }
        if (!align.empty()) options.align = align;
        if (!prior_name.empty()) {
          options.use_prior = prior_name != "none";
          options.prior_trajectory = prior_name == "full";
        }
        // What the model actually gets: a model without a prior input gets none whatever is asked.
        options.prior_fed = !options.use_prior || model_options.prior.type == "none" ? "none"
                            : options.prior_trajectory                             ? "full"
                                                                                   : "rig";
        options.check();
        const auto scenes = eval::open_benchmark_scenes(options, data_root);
        std::vector<data::ClipRef> refs;
        for (size_t s = 0; s < scenes.size(); ++s) {
          const auto part = eval::evaluation_clips(*scenes[s], options, static_cast<int64_t>(s));
          refs.insert(refs.end(), part.begin(), part.end());
        }
        if (max_clips > 0 && static_cast<int64_t>(refs.size()) > max_clips) refs.resize(max_clips);
        spdlog::info("{}: {} scene(s), {} clip(s) from {}", options.benchmark, scenes.size(), refs.size(), file.string());
        // Clip k of each scene: count per scene as the loader produces them in order.
        std::vector<int64_t> clip_in_scene(refs.size());
        for (size_t k = 0; k < refs.size(); ++k) clip_in_scene[k] = (k > 0 && refs[k].scene == refs[k - 1].scene) ? clip_in_scene[k - 1] + 1 : 0;
        const auto resize = options.resize;
        const std::string points = infer::resolve_points(net, options.points, "eval.points");
        data::LoaderOptions lo;
        data::ClipLoader loader([&, resize](int64_t k) { return data::load_clip(*scenes[refs[k].scene], refs[k], resize); },
                                static_cast<int64_t>(refs.size()), lo);
        Progress bar(options.benchmark, static_cast<int64_t>(refs.size()));
        std::vector<eval::ClipResult> clips;
        std::set<std::string> datasets;
        int64_t views = 0;
        bool warned = false;
        for (size_t k = 0; k < refs.size(); ++k) {
          const auto clip = loader.next();
          TRIG_CHECK(clip.has_value(), "", "loader", "ended early");
          datasets.insert(clip->dataset);
          const auto prior_mode = !options.use_prior ? infer::PriorMode::kNone
                                  : options.prior_trajectory ? infer::PriorMode::kFull
                                                             : infer::PriorMode::kRig;
          const auto pred = infer::predict_clip(net, *clip, prior_mode, points, device);
          if (!warned && (!options.use_prior || model_options.prior.type == "none") && options.align == "none") {
            spdlog::warn("no camera prior: predictions are in normalised units; consider --align sim3");
            warned = true;
          }
          if (!save_predictions.empty())
            infer::write_prediction(fs::path(save_predictions) / clip->scene / ("clip_" + std::to_string(clip_in_scene[k]) + ".safetensors"), pred);
          // The prior fed in, scored beside the model: the clip's ground-truth rig and trajectory.
          auto r = eval::evaluate_clip(*clip, pred, options, clip->scene,
                                       eval::scores_prior(options) ? data::cam_from_ref(*clip) : at::Tensor());
          r.clip = clip_in_scene[k];
          views += r.images;
          clips.push_back(std::move(r));
          bar.update(static_cast<int64_t>(k + 1), views);
        }
        auto b = eval::aggregate(options.benchmark, clips, options);
        b.dataset = dataset_name(datasets, options.type);
        b.seconds = bar.seconds();
        spdlog::info("{}: {} views in {:.1f} s ({:.2f} views/s)", options.benchmark, b.views, b.seconds,
                     b.seconds > 0 ? b.views / b.seconds : 0.0);
        results.push_back(std::move(b));
        report_options = options;
      }
    }
    for (const auto& r : results) {
      for (const auto& l : r.nan_clips) spdlog::warn("{}: {}", r.benchmark, l);
      std::string line;
      for (const auto& n : eval::metric_names(report_options)) {
        char buf[64];
        std::snprintf(buf, sizeof(buf), " %s=%.4f", n.c_str(), r.metrics.at(n));
        line += buf;
      }
      spdlog::info("{}:{}", r.benchmark, line);
    }
    const auto files = eval::write_reports(output, results, report_options, report);
    spdlog::info("wrote {} report files to {}", files.size(), output);
    return 0;
  });
}
