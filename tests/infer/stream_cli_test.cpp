// trig_infer --stream end to end with the tiny model (random weights: these tests check equality with
// the clip path, the files and their parse-backs, and the errors — not accuracy), and trig_eval
// scoring the stream both as a drive and through its exported clips.

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <map>
#include <set>
#include <sstream>
#include <nlohmann/json.hpp>

#include "tests/support/shared_data.h"
#include "tests/support/synth_scene.h"
#include "trig/core/config.h"
#include "trig/data/prepared.h"
#include "trig/data/sampler.h"
#include "trig/infer/predict.h"
#include "trig/data/synth.h"
#include "trig/infer/drive_writer.h"
#include "trig/io/geometry_files.h"
#include "trig/io/image.h"
#include "trig/io/safetensors.h"
#include "trig/model/trig_model.h"
#include "trig/model/weights.h"

#ifdef TRIG_TOOLS_DIR
namespace trig::infer {
namespace {

// One JSON value per line of a .jsonl file.
std::vector<nlohmann::json> read_jsonl(const std::filesystem::path& path) {
  std::vector<nlohmann::json> out;
  std::istringstream lines(test::read_bytes(path));
  for (std::string line; std::getline(lines, line);)
    if (!line.empty()) out.push_back(nlohmann::json::parse(line));
  return out;
}
namespace fs = std::filesystem;

int run(const std::string& tool, const std::string& args, const fs::path& log) {
  const std::string cmd = std::string(TRIG_TOOLS_DIR) + "/" + tool + " " + args + " --threads 2 --log-level warn > " +
                          log.string() + " 2>&1";
  return std::system(cmd.c_str());
}

struct TinyDrive {
  test::ScratchDir dir;
  fs::path scene;
  std::string config = (test::source_dir() / "configs/model/tiny.yaml").string();
  std::string base;
  explicit TinyDrive(int64_t frames) {
    const auto so = test::one_scene(frames);
    scene = data::write_synthetic_scenes(dir / "drive", so, 1).at(0);
    model::TrigModel tiny(read_options<model::ModelOptions>(Config::load(config), "model"));
    model::save_weights(dir / "tiny.safetensors", *tiny);
    base = "--config " + config + " --checkpoint " + (dir / "tiny.safetensors").string() + " --scene " + scene.string() +
           " --height 56 --width 112";
  }
  std::string log(const fs::path& file) const { return test::read_bytes(file); }
};

// The first 2-frame clip of a rendered 2-camera scene at 112×56 (written under dir).
data::Clip first_test_clip(const fs::path& dir) {
  const auto scene_dir = data::write_synthetic_scenes(dir / "drive", test::one_scene(2), 1).at(0);
  const data::ScenePtr scene = data::PreparedScene::open(scene_dir);
  data::ClipOptions co;
  co.frames = 2;
  data::ResizeOptions ro;
  ro.width = 112;
  ro.height = 56;
  return data::load_clip(*scene, data::enumerate_clips({scene}, co).at(0), ro);
}

}  // namespace

// predict_clip runs the model in eval mode whatever mode the caller left it in (prior dropout 1 in
// training mode would drop the prior on every call), and hands it back in that mode.
TEST(Predict, RunsTheModelInEvalModeAndRestoresTheCallersMode) {
  test::ScratchDir dir;
  const auto clip = first_test_clip(dir.path());
  const std::string config = (test::source_dir() / "configs/model/tiny.yaml").string();
  model::TrigModel net(read_options<model::ModelOptions>(Config::load(config, {"model.prior.dropout=1"}), "model"));
  net->eval();
  const auto reference = predict_clip(net, clip, PriorMode::kFull, "depth", c10::Device(c10::kCPU));
  net->train();
  const auto again = predict_clip(net, clip, PriorMode::kFull, "depth", c10::Device(c10::kCPU));
  EXPECT_TRUE(net->is_training()) << "the caller's mode must be restored";
  EXPECT_TRUE(at::equal(again.depth, reference.depth)) << "prior dropout ran: the model was not in eval mode";
  EXPECT_TRUE(at::equal(again.cam_from_ref, reference.cam_from_ref));
}

// points: auto (the tools' default) takes the point head where the model has one and the depth where
// it has none (the learning recipes); a model without the head asked for it fails naming the option.
TEST(Predict, AutoPointsFollowTheModelsHeads) {
  test::ScratchDir dir;
  const auto clip = first_test_clip(dir.path());
  const std::string config = (test::source_dir() / "configs/model/tiny.yaml").string();
  model::TrigModel with_head(read_options<model::ModelOptions>(Config::load(config), "model"));
  model::TrigModel depth_only(read_options<model::ModelOptions>(Config::load(config, {"model.dpt.points=false"}), "model"));
  EXPECT_EQ(resolve_points(with_head, "auto"), "head");
  EXPECT_EQ(resolve_points(depth_only, "auto"), "depth");
  EXPECT_EQ(resolve_points(with_head, "depth"), "depth");
  test::expect_error([&] { resolve_points(with_head, "heads", "--points"); }, "--points", "auto, head or depth");
  const c10::Device cpu(c10::kCPU);
  const auto from_depth = predict_clip(depth_only, clip, PriorMode::kFull, resolve_points(depth_only, "auto"), cpu);
  EXPECT_TRUE(at::isfinite(from_depth.points).all().item<bool>());
  test::expect_error([&] { predict_clip(depth_only, clip, PriorMode::kFull, "head", cpu); }, "model", "point head");
  // The head's points differ from the depth's on an untrained model: auto really took the head.
  const auto head = predict_clip(with_head, clip, PriorMode::kFull, resolve_points(with_head, "auto"), cpu);
  const auto depth = predict_clip(with_head, clip, PriorMode::kFull, "depth", cpu);
  EXPECT_FALSE(at::allclose(head.points, depth.points));
}

TEST(StreamCli, OneSegmentCoveringTheDriveEqualsTheClipPath) {
  TinyDrive d(4);
  const auto clip_out = d.dir / "clip", stream_out = d.dir / "stream";
  ASSERT_EQ(run("trig_infer", d.base + " --frames 4 --output " + clip_out.string(), d.dir / "a.txt"), 0) << d.log(d.dir / "a.txt");
  ASSERT_EQ(run("trig_infer", d.base + " --stream --segment 4 --export-clips 4 --output " + stream_out.string(), d.dir / "b.txt"), 0)
      << d.log(d.dir / "b.txt");
  const auto name = d.scene.filename();
  const auto a = io::SafetensorsFile::open(clip_out / name / "clip_0.safetensors");
  const auto b = io::SafetensorsFile::open(stream_out / name / "clip_0.safetensors");
  for (const char* key : {"frame_index", "depth", "points", "cam_from_ref", "depth_conf", "points_conf"})
    EXPECT_TRUE(at::equal(a.tensor(key), b.tensor(key))) << key;
  for (const char* cam : {"CAM_00", "CAM_01"})
    for (int f = 0; f < 4; ++f) {
      const auto file = fs::path("depth") / cam / ("00000" + std::to_string(f) + ".png");
      EXPECT_EQ(test::read_bytes(clip_out / name / file), test::read_bytes(stream_out / name / file)) << file;
      const auto conf = fs::path("confidence") / cam / ("00000" + std::to_string(f) + ".png");
      EXPECT_EQ(test::read_bytes(clip_out / name / conf), test::read_bytes(stream_out / name / conf)) << conf;
    }
  // The clip path writes camera 0's trajectory in the clip's reference frame, which is the drive frame.
  // (Inverted there with Eigen, here with ATen: equal to rounding.)
  const auto ta = io::read_tum_trajectory(clip_out / name / "clip_0_CAM_00.tum");
  const auto tb = io::read_tum_trajectory(stream_out / name / "trajectory_CAM_00.tum");
  ASSERT_EQ(ta.size(), 4u);
  ASSERT_EQ(tb.size(), 4u);
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(ta[i].timestamp_s, tb[i].timestamp_s);
    EXPECT_LT((ta[i].world_from_cam - tb[i].world_from_cam).cwiseAbs().maxCoeff(), 1e-12) << i;
  }
  const auto stats = nlohmann::json::parse(test::read_bytes(stream_out / name / "stream_stats.json"));
  EXPECT_EQ(stats["mode"], "full");
  EXPECT_EQ(stats["segments"], 1);
  EXPECT_EQ(stats["frames_emitted"], 4);
  EXPECT_EQ(stats["complete"], true);
  EXPECT_GT(stats["peak_rss_mb"].get<double>(), 0);
}

TEST(StreamCli, WritesTheDriveAndTrigEvalScoresIt) {
  TinyDrive d(9);
  const auto out = d.dir / "stream";
  for (const std::string mode : {"", " --prior none"}) {
    ASSERT_EQ(run("trig_infer", d.base + " --stream --segment 4 --overlap 1 --export-clips 3 --output " + out.string() + mode,
                  d.dir / "s.txt"),
              0)
        << d.log(d.dir / "s.txt");
    const auto so = out / d.scene.filename();
    const auto stats = nlohmann::json::parse(test::read_bytes(so / "stream_stats.json"));
    EXPECT_EQ(stats["mode"], mode.empty() ? "full" : "none");
    EXPECT_EQ(stats["metric"], mode.empty());
    EXPECT_EQ(stats["segments"], 3);
    // The seams are appended to seams.jsonl, one line each; stream_stats.json holds their count.
    EXPECT_EQ(stats["seams"], 2);
    EXPECT_EQ(read_jsonl(so / "seams.jsonl").size(), 2u);
    EXPECT_EQ(io::read_tum_trajectory(so / "trajectory_CAM_01.tum").size(), 9u);
    EXPECT_GT(io::read_ply(so / "drive.ply").points.size(0), 0);
    EXPECT_EQ(io::read_depth_png(so / "depth/CAM_01/000008.png").sizes(), (at::IntArrayRef{56, 112}));
    size_t lines = 0;
    for (size_t p = 0; (p = test::read_bytes(so / "poses.jsonl").find('\n', p)) != std::string::npos; ++p) ++lines;
    EXPECT_EQ(lines, 18u);
    for (int k = 0; k < 3; ++k) EXPECT_TRUE(fs::exists(so / ("clip_" + std::to_string(k) + ".safetensors")));
    // As a drive, and as clips.
    const auto ev = d.dir / "eval";
    ASSERT_EQ(run("trig_eval", "--drive " + out.string() + " --data-root " + (d.dir / "drive").string() + " --output " + ev.string(),
                  d.dir / "e.txt"),
              0)
        << d.log(d.dir / "e.txt");
    const auto r = nlohmann::json::parse(test::read_bytes(ev / "results.json"));
    ASSERT_EQ(r["drives"].size(), 1u);
    EXPECT_EQ(r["drives"][0]["frames"], 9);
    EXPECT_EQ(r["drives"][0]["mode"], mode.empty() ? "full" : "none");
    EXPECT_TRUE(r["drives"][0]["ate"]["unaligned"].is_number());
    EXPECT_TRUE(r["drives"][0]["abs_rel"].is_number());
    EXPECT_TRUE(fs::exists(ev / ("topdown_" + d.scene.filename().string() + ".png")));
    ASSERT_EQ(run("trig_eval", "--predictions " + out.string() + " --data-root " + (d.dir / "drive").string() + " --align sim3 --output " +
                      (d.dir / "eval_clips").string(),
                  d.dir / "p.txt"),
              0)
        << d.log(d.dir / "p.txt");
  }
}

// The causal stream: with one segment covering the drive it equals the causal model's clip path (the
// batch forward, banded), and on a longer drive every prior mode runs, writes and is scored.
TEST(StreamCli, CausalStreamEqualsTheCausalClipPathAndRunsInEveryPriorMode) {
  TinyDrive d(9);
  const std::string causal = " --set model.causal.enabled=true --set model.causal.window=2 --set model.prior.scale=rig";
  const auto clip_out = d.dir / "clip", stream_out = d.dir / "stream";
  ASSERT_EQ(run("trig_infer", d.base + causal + " --frames 9 --output " + clip_out.string(), d.dir / "a.txt"), 0)
      << d.log(d.dir / "a.txt");
  ASSERT_EQ(run("trig_infer", d.base + causal + " --stream --stream-mode causal --segment 9 --export-clips 9 --output " +
                    stream_out.string(),
                d.dir / "b.txt"),
            0)
      << d.log(d.dir / "b.txt");
  const auto name = d.scene.filename();
  const auto a = io::SafetensorsFile::open(clip_out / name / "clip_0.safetensors");
  const auto b = io::SafetensorsFile::open(stream_out / name / "clip_0.safetensors");
  for (const char* key : {"depth", "points", "cam_from_ref", "depth_conf", "points_conf"}) {
    const auto x = a.tensor(key).to(at::kDouble), y = b.tensor(key).to(at::kDouble);
    ASSERT_EQ(x.sizes(), y.sizes()) << key;
    EXPECT_LE((x - y).abs().max().item<double>(), 1e-4 * std::max(1.0, x.abs().max().item<double>())) << key;
  }
  auto stats = nlohmann::json::parse(test::read_bytes(stream_out / name / "stream_stats.json"));
  EXPECT_EQ(stats["stream_mode"], "causal");
  EXPECT_EQ(stats["causal_window"], 2);
  EXPECT_EQ(stats["frames_emitted"], 9);
  EXPECT_GT(stats["cache_mb"].get<double>(), 0);

  for (const std::string prior : {"full", "rig", "none"}) {
    const auto out = d.dir / ("causal_" + prior);
    ASSERT_EQ(run("trig_infer", d.base + causal + " --stream --stream-mode causal --segment 4 --overlap 1 --prior " + prior +
                      " --output " + out.string(),
                  d.dir / "c.txt"),
              0)
        << d.log(d.dir / "c.txt");
    stats = nlohmann::json::parse(test::read_bytes(out / name / "stream_stats.json"));
    EXPECT_EQ(stats["mode"], prior) << prior;
    EXPECT_EQ(stats["metric"], prior != "none") << prior;
    EXPECT_EQ(stats["segments"], 3) << prior;
    EXPECT_EQ(stats["frames_emitted"], 9) << prior;
    EXPECT_EQ(io::read_tum_trajectory(out / name / "trajectory_CAM_01.tum").size(), 9u) << prior;
    const auto ev = d.dir / ("eval_" + prior);
    ASSERT_EQ(run("trig_eval", "--drive " + out.string() + " --data-root " + (d.dir / "drive").string() + " --output " + ev.string(),
                  d.dir / "e.txt"),
              0)
        << d.log(d.dir / "e.txt");
    const auto r = nlohmann::json::parse(test::read_bytes(ev / "results.json"));
    EXPECT_EQ(r["drives"][0]["frames"], 9) << prior;
  }
  // The chunked stream takes the rig-only prior too (SE(3) seams, metric).
  const auto rig_out = d.dir / "chunked_rig";
  ASSERT_EQ(run("trig_infer", d.base + causal + " --stream --segment 4 --overlap 1 --prior rig --output " + rig_out.string(),
                d.dir / "r.txt"),
            0)
      << d.log(d.dir / "r.txt");
  stats = nlohmann::json::parse(test::read_bytes(rig_out / name / "stream_stats.json"));
  EXPECT_EQ(stats["mode"], "rig");
  EXPECT_EQ(stats["metric"], true);
  EXPECT_EQ(stats["seams"], 2);
  const auto seams = read_jsonl(rig_out / name / "seams.jsonl");
  ASSERT_EQ(seams.size(), 2u);
  for (const auto& seam : seams) EXPECT_DOUBLE_EQ(seam["align_scale"].get<double>(), 1.0);
  // A non-causal model is refused with one line naming the option.
  const auto log = d.dir / "refused.txt";
  EXPECT_NE(run("trig_infer", d.base + " --stream --stream-mode causal --output " + (d.dir / "x").string(), log), 0);
  const auto text = d.log(log);
  EXPECT_NE(text.find("--stream-mode"), std::string::npos) << text;
  EXPECT_NE(text.find("model.causal.enabled"), std::string::npos) << text;
  // The rig-only prior on a model with the clip scale.
  EXPECT_NE(run("trig_infer", d.base + " --frames 4 --prior rig --output " + (d.dir / "y").string(), log), 0);
  EXPECT_NE(d.log(log).find("prior.scale: rig"), std::string::npos) << d.log(log);
}

TEST(StreamCli, AKilledRunLeavesEveryFileReadableUpToItsLastTimestamp) {
  TinyDrive d(40);
  const auto out = d.dir / "stream";
  const auto so = out / d.scene.filename();
  // Started in the background and killed (SIGKILL: no handler runs) once a few segments are out.
  const std::string cmd = std::string(TRIG_TOOLS_DIR) + "/trig_infer " + d.base + " --stream --segment 2 --output " +
                          out.string() + " --threads 1 --log-level warn > " + (d.dir / "log.txt").string() +
                          " 2>&1 & pid=$!; for i in $(seq 1200); do grep -Eqs '\"frames_emitted\": ([4-9]|[1-9][0-9]+),' " +
                          (so / "stream_stats.json").string() + " && break; sleep 0.02; done; kill -9 $pid; wait $pid";
  std::system(cmd.c_str());
  const auto stats = nlohmann::json::parse(test::read_bytes(so / "stream_stats.json"));
  const int64_t written = io::read_tum_trajectory(so / "trajectory_CAM_00.tum").size();
  EXPECT_GE(written, 4);
  if (stats["complete"] == true) GTEST_SKIP() << "the run ended before the kill (" << written << " timestamps)";
  EXPECT_LT(written, 40);
  // Every file reads, and they agree up to the last timestamp each has.
  EXPECT_GE(static_cast<int64_t>(io::read_tum_trajectory(so / "trajectory_CAM_01.tum").size()), written - 1);
  const auto cloud = io::read_ply(so / "drive.ply");
  EXPECT_GT(cloud.points.size(0), 0);
  const auto poses = test::read_bytes(so / "poses.jsonl");
  int64_t lines = 0;
  for (size_t b = 0, e; (e = poses.find('\n', b)) != std::string::npos; b = e + 1, ++lines)
    EXPECT_NO_THROW(nlohmann::json::parse(poses.substr(b, e - b)));
  EXPECT_GE(lines, 2 * (written - 1));
  for (int64_t f = 0; f + 1 < written; ++f)
    EXPECT_EQ(io::read_depth_png(so / "depth/CAM_01" / io::frame_file(f, ".png")).size(0), 56) << f;
}

TEST(StreamCli, BadOptionsAreClearErrorsNamingTheOption) {
  TinyDrive d(5);
  const auto out = " --output " + (d.dir / "out").string();
  auto fails_naming = [&](const std::string& args, const std::string& word) {
    const auto log = d.dir / "err.txt";
    EXPECT_NE(run("trig_infer", args + out, log), 0) << args;
    EXPECT_NE(d.log(log).find(word), std::string::npos) << args << "\n" << d.log(log);
  };
  fails_naming(d.base + " --stream --segment 1", "--segment");
  fails_naming(d.base + " --stream --segment 4 --overlap 4", "--overlap");
  fails_naming(d.base + " --stream --segment 6", "fewer than one segment of 6");
  fails_naming(d.base + " --stream --segment 4 --start 3", "--segment");
  // A rig folder without ego poses with the full prior; with --prior none it streams (and with the
  // deprecated spelling --no-prior).
  const auto rig = d.dir / "rig";
  fs::copy(d.scene, rig, fs::copy_options::recursive);
  const auto info = data::read_scene_json(rig / "scene.json");
  fs::remove(rig / "scene.json");
  std::string yaml = "dataset: mine\nscene: rig\ncameras:\n";
  for (const auto& c : info.cameras) {
    auto m = [](const auto& x) {
      std::string s = "[";
      for (int i = 0; i < x.rows(); ++i) {
        s += i ? ", [" : "[";
        for (int j = 0; j < x.cols(); ++j) s += (j ? ", " : "") + std::to_string(x(i, j));
        s += "]";
      }
      return s + "]";
    };
    yaml += "  - {name: " + c.name + ", K: " + m(c.K) + ", ego_from_cam: " + m(c.ego_from_cam) + "}\n";
  }
  test::write_bytes(rig / "rig.yaml", yaml);
  const std::string rig_base = "--config " + d.config + " --checkpoint " + (d.dir / "tiny.safetensors").string() + " --scene " +
                               rig.string() + " --height 56 --width 112 --stream --segment 3 --overlap 1";
  fails_naming(rig_base, "--prior none");
  EXPECT_EQ(run("trig_infer", rig_base + " --prior none" + out, d.dir / "ok.txt"), 0) << d.log(d.dir / "ok.txt");
  EXPECT_EQ(run("trig_infer", rig_base + " --no-prior" + out, d.dir / "ok.txt"), 0) << d.log(d.dir / "ok.txt");
  EXPECT_NE(test::read_bytes(d.dir / "ok.txt").find("--no-prior is --prior none"), std::string::npos);
  fails_naming(d.base + " --segment 4", "--stream");  // a stream option without --stream
  // --odometry-drift: malformed, negative, without --stream, with --prior rig or none.
  fails_naming(d.base + " --stream --segment 3 --odometry-drift 5", "expected PCT,DEG");
  fails_naming(d.base + " --stream --segment 3 --odometry-drift -1,0.2", "must be >= 0");
  fails_naming(d.base + " --odometry-drift 5,0.25", "--stream");
  fails_naming(d.base + " --stream --segment 3 --odometry-drift 5,0.25 --prior rig", "needs --prior full");
  fails_naming(d.base + " --stream --segment 3 --odometry-drift 5,0.25 --prior none", "needs --prior full");
  fails_naming(rig_base + " --odometry-drift 5,0.25", "no ego poses");  // the fusion needs the scene's poses
  // --model-length-factor: not positive, without --stream, where the motion is not the model's.
  fails_naming(d.base + " --stream --segment 3 --prior rig --model-length-factor 0", "must be > 0");
  fails_naming(d.base + " --model-length-factor 1.5", "--stream");
  fails_naming(d.base + " --stream --segment 3 --model-length-factor 1.5", "needs --prior rig or --odometry-drift");
  fails_naming(d.base + " --stream --segment 3 --estimate-odometry-scale --odometry-drift 0,0.25", "needs a translation drift");
}

// The drive viewer (scripts/view_drive.py, docs/viewer.md) on a drive streamed here: its scene read
// back as a browser receives it (nodes, the cloud within its budget, poses equal to the TUM files, the
// ground truth) by tests/python/test_view_drive.py. Skips without viser in .venv, except where
// TRIG_REQUIRE_VIEWER=1 (.ci/run: its .venv installs viser).
TEST(StreamCli, TheViewerReadsTheStreamedDriveBack) {
  TinyDrive d(9);
  const auto out = d.dir / "stream";
  ASSERT_EQ(run("trig_infer", d.base + " --stream --segment 4 --overlap 1 --output " + out.string(), d.dir / "s.txt"), 0)
      << d.log(d.dir / "s.txt");
  const auto log = d.dir / "viewer.txt";
  const std::string cmd = std::string(TRIG_VENV_PYTHON) + " " + (test::source_dir() / "tests/python/test_view_drive.py").string() +
                          " " + (out / d.scene.filename()).string() + " " + d.scene.string() + " > " + log.string() + " 2>&1";
  const int rc = std::system(cmd.c_str());
  const int status = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  const char* required = std::getenv("TRIG_REQUIRE_VIEWER");
  if (status == 77 && !(required && std::string(required) == "1")) GTEST_SKIP() << "needs viser in " TRIG_VENV_PYTHON;
  EXPECT_EQ(status, 0) << test::read_bytes(log);
  std::printf("%s", test::read_bytes(log).c_str());
}

namespace {
// Five small scenes under one root, and the tiny model's command line for a data-set run.
struct TinyDataSet {
  test::ScratchDir dir;
  std::vector<std::string> names;
  std::string base;
  TinyDataSet() {
    fs::create_directories(dir / "root");
    for (int64_t k = 0; k < 5; ++k) {
      auto so = test::one_scene(4, 2, 30 + k);
      const auto written = data::write_synthetic_scenes(dir / "tmp", so, 1).at(0);
      const auto name = "scene_" + std::to_string(k);
      fs::rename(written, dir / "root" / name);
      names.push_back(data::read_scene_json(dir / "root" / name / "scene.json").scene);
    }
    const std::string config = (test::source_dir() / "configs/model/tiny.yaml").string();
    model::TrigModel tiny(read_options<model::ModelOptions>(Config::load(config), "model"));
    model::save_weights(dir / "tiny.safetensors", *tiny);
    base = "--config " + config + " --checkpoint " + (dir / "tiny.safetensors").string() +
           " --height 56 --width 112 --stream --segment 3 --overlap 1 --no-maps";
  }
  // The exit status of trig_infer (not the shell's encoding), on the data set's root unless `args` names one.
  int exit_status(const std::string& args, const fs::path& log) const {
    const bool own_root = args.find("--scenes ") != std::string::npos;
    const int rc = run("trig_infer", base + (own_root ? "" : " --scenes " + (dir / "root").string()) + " " + args, log);
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  }
};
}  // namespace

// A data set through the stream: two shards cover every scene exactly once; a rerun skips the scenes
// whose done.json exists (their files untouched) and redoes a partial one; a scene whose scene.json is
// corrupted is reported while the others finish, and the exit status counts the failures.
TEST(StreamDataSet, ShardsCoverEverySceneOnceResumeAndCountFailures) {
  TinyDataSet d;
  const auto out = d.dir / "out";
  for (const char* shard : {"0/2", "1/2"})
    ASSERT_EQ(d.exit_status(std::string("--shard ") + shard + " --output " + out.string(), d.dir / "shard.txt"), 0)
        << test::read_bytes(d.dir / "shard.txt");
  std::set<std::string> seen;
  for (const auto& name : d.names) {
    ASSERT_TRUE(fs::exists(out / name / "done.json")) << name;
    const auto done = nlohmann::json::parse(test::read_bytes(out / name / "done.json"));
    seen.insert(done["scene"].get<std::string>());
    EXPECT_EQ(done["shard"][1], 2);
    EXPECT_EQ(io::read_tum_trajectory(out / name / ("trajectory_" + nlohmann::json::parse(test::read_bytes(out / name / "stream_stats.json"))["cameras"][0].get<std::string>() + ".tum")).size(), 4u);
  }
  EXPECT_EQ(seen.size(), 5u);
  // Shard k takes scenes k, k + 2, ...: scene_1 and scene_3 by shard 1.
  EXPECT_EQ(nlohmann::json::parse(test::read_bytes(out / d.names[1] / "done.json"))["shard"][0], 1);
  EXPECT_EQ(nlohmann::json::parse(test::read_bytes(out / d.names[2] / "done.json"))["shard"][0], 0);

  // A run killed after two scenes: scenes 0 and 1 done, scene 2 partial (no done.json).
  const auto resumed = d.dir / "resumed";
  ASSERT_EQ(d.exit_status("--output " + resumed.string(), d.dir / "first.txt"), 0) << test::read_bytes(d.dir / "first.txt");
  for (int k = 2; k < 5; ++k) fs::remove(resumed / d.names[k] / "done.json");
  for (int k = 3; k < 5; ++k) fs::remove_all(resumed / d.names[k]);
  test::write_bytes(resumed / d.names[2] / "stale.txt", "left by the killed run");
  const auto before = fs::last_write_time(resumed / d.names[0] / "drive.ply");
  const auto stats_before = test::read_bytes(resumed / d.names[1] / "stream_stats.json");
  const auto done_before = test::read_bytes(resumed / d.names[0] / "done.json");
  ASSERT_EQ(d.exit_status("--output " + resumed.string(), d.dir / "resume.txt"), 0) << test::read_bytes(d.dir / "resume.txt");
  EXPECT_EQ(fs::last_write_time(resumed / d.names[0] / "drive.ply"), before);
  EXPECT_EQ(test::read_bytes(resumed / d.names[1] / "stream_stats.json"), stats_before);
  EXPECT_EQ(test::read_bytes(resumed / d.names[0] / "done.json"), done_before);  // skipped, not redone
  EXPECT_FALSE(fs::exists(resumed / d.names[2] / "stale.txt"));  // the partial scene was redone
  for (const auto& name : d.names) EXPECT_TRUE(fs::exists(resumed / name / "done.json")) << name;

  // A corrupted scene.json: reported, the other four finish, the exit status is 1.
  test::write_bytes(d.dir / "root" / "scene_3" / "scene.json", "{\"format\": \"trig-scene\", ");
  const auto broken = d.dir / "broken";
  EXPECT_EQ(d.exit_status("--output " + broken.string(), d.dir / "broken.txt"), 1);
  const auto log = test::read_bytes(d.dir / "broken.txt");
  EXPECT_NE(log.find("scene_3"), std::string::npos) << log;
  EXPECT_NE(log.find("1 of 5 scene(s) failed"), std::string::npos) << log;
  for (int k : {0, 1, 2, 4}) EXPECT_TRUE(fs::exists(broken / d.names[k] / "done.json")) << k;
}

TEST(StreamDataSet, BadInputsAreOneClearLine) {
  TinyDataSet d;
  const auto out = " --output " + (d.dir / "out").string();
  auto fails_naming = [&](const std::string& args, const std::string& word) {
    const auto log = d.dir / "err.txt";
    const int status = d.exit_status(args + out, log);
    EXPECT_NE(status, 0) << args;
    EXPECT_NE(test::read_bytes(log).find(word), std::string::npos) << args << "\n" << test::read_bytes(log);
  };
  fails_naming("--scenes " + (d.dir / "root").string() + " --scene " + (d.dir / "root" / "scene_0").string(), "--scene");
  fs::create_directories(d.dir / "empty");
  fails_naming("--scenes " + (d.dir / "empty").string(), "holds no scene folder");
  test::write_bytes(d.dir / "split.txt", "scene_0\nscene_9\n");
  fails_naming("--split " + (d.dir / "split.txt").string(), "scene_9");
  fails_naming("--shard 3/2", "0 <= k < N");
  fails_naming("--shard 1", "expected k/N");
}

// The figure itself belongs in docs/benchmarks.md (scripts/bench_stream.sh); this guards the property:
// nothing of the drive is held beyond the current segment and the writers' bounded state. Peak RSS of
// a stream of `longer` timestamps within 5 % of one of `shorter`.
void expect_flat_peak_memory(int64_t shorter, int64_t longer, int64_t cameras, int64_t width, int64_t height) {
  test::ScratchDir dir;
  const auto so = test::one_scene(longer, cameras, 11, width, height);
  const auto scene = data::write_synthetic_scenes(dir / "drive", so, 2).at(0);
  const std::string config = (test::source_dir() / "configs/model/tiny.yaml").string();
  model::TrigModel tiny(read_options<model::ModelOptions>(Config::load(config), "model"));
  model::save_weights(dir / "tiny.safetensors", *tiny);
  std::map<int64_t, double> rss;
  for (int64_t n : {shorter, longer}) {
    const auto out = dir / ("out_" + std::to_string(n));
    ASSERT_EQ(run("trig_infer", "--config " + config + " --checkpoint " + (dir / "tiny.safetensors").string() + " --scene " +
                                    scene.string() + " --height " + std::to_string(height) + " --width " + std::to_string(width) +
                                    " --stream --segment 4 --overlap 1 --no-maps --max-frames " + std::to_string(n) +
                                    " --output " + out.string(),
                  dir / "log.txt"),
              0)
        << test::read_bytes(dir / "log.txt");
    const auto stats = nlohmann::json::parse(test::read_bytes(out / scene.filename() / "stream_stats.json"));
    EXPECT_EQ(stats["frames_emitted"], n);
    rss[n] = stats["peak_rss_mb"].get<double>();
  }
  std::printf("peak RSS: N=%lld %.1f MB, N=%lld %.1f MB\n", static_cast<long long>(shorter), rss[shorter],
              static_cast<long long>(longer), rss[longer]);
  EXPECT_LT(rss[longer], rss[shorter] * 1.05) << "N=" << shorter << ": " << rss[shorter] << " MB, N=" << longer << ": "
                                               << rss[longer] << " MB";
}

// The default tier: 2 × 160 against 2 × 40 at 112×56 (a sixth of the cameras, 40 % of the timestamps
// and 38 % of the pixels of the slow tier): per-timestamp growth would show the same way.
TEST(StreamCli, PeakMemoryIsFlatInTheDriveLength) { expect_flat_peak_memory(40, 160, 2, 112, 56); }

// The slow tier (ctest -L slow, scripts/test_slow.sh): 6 × 400 against 6 × 100 at the recipe's 168×98.
TEST(SlowStream, PeakMemoryIsFlatInTheDriveLength) { expect_flat_peak_memory(100, 400, 6, 168, 98); }

}  // namespace trig::infer
#endif
