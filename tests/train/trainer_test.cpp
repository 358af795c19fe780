// The trainer end to end on tiny synthetic scenes: exact resume, crash-safe checkpoints, skipped
// non-finite steps, the logs, and trig_train's command line (trig/train/trainer.h, tools/trig_train).

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <iostream>
#include <limits>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>

#include "tests/support/process.h"
#include "tests/support/shared_data.h"
#include "trig/data/synth.h"
#include "trig/io/file.h"
#include "trig/model/weights.h"
#include "trig/train/scalar_log.h"
#include "trig/train/losses.h"
#include "trig/train/trainer.h"

namespace trig::train {
namespace {
namespace fs = std::filesystem;

// One synthetic scene of 4 frames × 2 cameras, written once for the whole binary (removed at exit).
struct SharedScenes {
  fs::path dir = fs::temp_directory_path() / ("trig_train_test_scenes_" + std::to_string(::getpid()));
  SharedScenes() {
    fs::remove_all(dir);
    data::SynthOptions o;
    o.scenes = 1;
    o.frames = 4;
    o.cameras = 2;
    o.width = 112;
    o.height = 56;
    o.seed = 5;
    data::write_synthetic_scenes(dir, o);
  }
  ~SharedScenes() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
};
const fs::path& scenes_dir() {
  static const SharedScenes scenes;
  return scenes.dir;
}

// The tiny model at 112×56 (8×4 patches), 2-frame clips, prior dropout on (so the RNG matters).
std::string config_text(int64_t steps, const std::string& extra_train = "") {
  return "_base_: " + (test::source_dir() / "configs/model/tiny.yaml").string() +
         "\n"
         "model: {prior: {dropout: 0.3}}\n"
         "data:\n"
         "  seed: 1\n"
         "  datasets: [{type: prepared, root: " + scenes_dir().string() + "}]\n"
         "  clip: {frames: 2}\n"
         "  resize: {width: 112, height: 56}\n"
         "  jitter: {probability: 0.5}\n"
         "  loader: {workers: 2, prefetch: 2}\n"
         "train:\n"
         "  steps: " + std::to_string(steps) + "\n"
         "  batch_size: 1\n"
         "  accumulation: 2\n"
         "  checkpoint_every: 3\n"
         "  keep_checkpoints: 5\n"
         "  log_every: 100\n"
         "  plot: false\n"
         "  optim: {lr: 1.0e-3}\n" + extra_train;
}

Config make_config(int64_t steps, const std::string& extra = "") { return Config::from_string(config_text(steps, extra), "test.yaml"); }

RunOptions run_options(const fs::path& out, const std::string& resume = "", int64_t stop_after = -1) {
  RunOptions r;
  r.output = out;
  r.resume = resume;
  r.stop_after = stop_after;
  r.progress = false;
  return r;
}

io::NamedTensors parameters_of(Trainer& t) { return model::state_dict(*t.model()); }

TEST(Trainer, ResumeContinuesBitExactly) {
  test::ScratchDir tmp;
  // 6 steps straight.
  Trainer straight(make_config(6), run_options(tmp.path() / "straight"));
  const auto wall_start = std::chrono::steady_clock::now();
  const auto a = straight.run();
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  ASSERT_EQ(a.steps_done, 6);
  ASSERT_EQ(a.losses.size(), 6u);
  // The step-time breakdown covers every step and no more than the run's wall time.
  const auto& t = a.times;
  EXPECT_EQ(t.steps, 6);
  for (double part : {t.data, t.forward, t.loss, t.backward, t.optimizer, t.bookkeeping}) EXPECT_GT(part, 0.0);
  EXPECT_LE(t.data + t.forward + t.loss + t.backward + t.optimizer + t.validation + t.bookkeeping, wall);
  // 3 steps, stop (as an interrupted run), then a new process-like trainer resumes for the other 3.
  {
    Trainer first(make_config(6), run_options(tmp.path() / "split", "", 3));
    const auto r = first.run();
    EXPECT_TRUE(r.interrupted);
    EXPECT_EQ(r.steps_done, 3);
    EXPECT_EQ(r.last_checkpoint.filename().string(), "step_00000003");
  }
  Trainer second(make_config(6), run_options(tmp.path() / "split", "auto"));
  EXPECT_EQ(second.state().step, 3);
  EXPECT_EQ(second.state().samples, 6);  // 3 steps × 2 accumulated clips
  const auto b = second.run();
  ASSERT_EQ(b.losses.size(), 3u);
  for (size_t i = 0; i < 3; ++i) EXPECT_EQ(a.losses[3 + i], b.losses[i]) << "step " << 3 + i;
  const auto pa = parameters_of(straight), pb = parameters_of(second);
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(at::equal(pa[i].second, pb[i].second)) << pa[i].first;
  // Training changed the weights (the comparison above is not trivially true).
  Trainer fresh(make_config(6), run_options(tmp.path() / "fresh"));
  const auto p0 = parameters_of(fresh);
  EXPECT_FALSE(at::equal(p0.back().second, pa.back().second));

  // metrics.csv of the resumed run has each step once, in order.
  const auto cols = read_csv_columns(tmp.path() / "split" / "metrics.csv");
  EXPECT_EQ(cols.at("step"), (std::vector<double>{0, 1, 2, 3, 4, 5}));
  for (size_t i = 0; i < 6; ++i) EXPECT_EQ(cols.at("loss")[i], a.losses[i]);
  // A checkpoint folder is what trig_eval / trig_infer take as --checkpoint.
  const auto w = model::read_weights(tmp.path() / "split" / "checkpoints" / "step_00000006");
  EXPECT_EQ(w.size(), pb.size());
}

TEST(Trainer, WeightAverageIsWhatTheCheckpointServesAndResumesExactly) {
  test::ScratchDir tmp;
  const std::string ema = "  ema: {decay: 0.5, warmup: false}\n";
  auto tensor = [](const io::NamedTensors& all, const std::string& name) {
    const auto* t = io::find_tensor(all, name);
    EXPECT_NE(t, nullptr) << name;
    return t ? *t : at::Tensor();
  };
  Trainer straight(make_config(4, ema), run_options(tmp.path() / "straight"));
  straight.run();
  const auto trained = parameters_of(straight);  // the live weights after 4 steps
  const auto dir = tmp.path() / "straight" / "checkpoints" / "step_00000004";
  const auto average = model::read_weights(dir);
  const auto live = model::read_weights(dir / "train_weights.safetensors");
  ASSERT_EQ(average.size(), trained.size());
  int differ = 0;
  for (const auto& [name, value] : trained) {
    EXPECT_TRUE(at::equal(tensor(live, name), value)) << name;
    if (!at::equal(tensor(average, name), value)) ++differ;
  }
  EXPECT_GE(differ, 10) << "model.safetensors should hold the average, not the trained weights";
  // Split at step 2 and resumed: the same trained weights and the same average, bit for bit.
  {
    Trainer first(make_config(4, ema), run_options(tmp.path() / "split", "", 2));
    first.run();
  }
  Trainer second(make_config(4, ema), run_options(tmp.path() / "split", "auto"));
  second.run();
  const auto resumed_average = model::read_weights(tmp.path() / "split" / "checkpoints" / "step_00000004");
  for (const auto& [name, value] : parameters_of(second)) {
    EXPECT_TRUE(at::equal(value, tensor(trained, name))) << name;
    EXPECT_TRUE(at::equal(tensor(resumed_average, name), tensor(average, name))) << name;
  }
}

TEST(Trainer, ValidationLogsLossesAndThePapersMetrics) {
  test::ScratchDir tmp;
  const auto text = config_text(2, "  val_every: 2\n  val_clips: 2\n") +
                    "val_data:\n"
                    "  datasets: [{type: prepared, root: " + scenes_dir().string() + "}]\n"
                    "  clip: {frames: 2}\n"
                    "  resize: {width: 112, height: 56}\n";
  Trainer t(Config::from_string(text, "val.yaml"), run_options(tmp.path()));
  t.run();
  const auto cols = read_csv_columns(tmp.path() / "metrics.csv");
  ASSERT_EQ(cols.at("step").size(), 2u);
  EXPECT_TRUE(std::isnan(cols.at("val_loss")[0])) << "no validation at step 1";
  const double loss = cols.at("val_loss")[1], abs_rel = cols.at("val_abs_rel")[1], delta = cols.at("val_delta_1.25")[1],
               auc = cols.at("val_auc30")[1];
  EXPECT_TRUE(std::isfinite(loss));
  EXPECT_GT(abs_rel, 0.0);  // an untrained model is not exact
  EXPECT_TRUE(std::isfinite(abs_rel));
  EXPECT_GE(delta, 0.0);
  EXPECT_LE(delta, 1.0);
  EXPECT_GE(auc, 0.0);
  EXPECT_LE(auc, 100.0);
  // 2 clips of 2 frames × 2 cameras: val_auc30 is trig_eval's number, over camera 0's ego poses (one
  // pair per clip); the pooled one has a pair per camera stream and clip, under its own name.
  EXPECT_EQ(cols.at("val_pose_pairs")[1], 2.0);
  EXPECT_EQ(cols.at("val_pose_pairs_all_cameras")[1], 4.0);
  EXPECT_GE(cols.at("val_auc30_all_cameras")[1], 0.0);
  EXPECT_GE(cols.at("val_pose_median_deg")[1], 0.0);
  EXPECT_TRUE(std::isfinite(cols.at("val_pose_traj")[1]));
}

TEST(Trainer, ResumeRefusesAnotherSchedule) {
  test::ScratchDir tmp;
  Trainer t(make_config(4), run_options(tmp.path(), "", 3));
  t.run();
  try {
    Trainer other(make_config(8), run_options(tmp.path(), "auto"));
    FAIL() << "a checkpoint of a 4-step schedule must not resume an 8-step one";
  } catch (const trig::Error& e) {
    EXPECT_NE(std::string(e.what()).find("train.steps is 8"), std::string::npos) << e.what();
  }
}

TEST(Trainer, KilledCheckpointWriteLeavesThePreviousOneLoadable) {
  test::ScratchDir tmp;
  const auto dir = tmp.path() / "checkpoints";
  CheckpointContents c;
  c.state.step = 1;
  c.state.total_steps = 10;
  c.model = {{"w", at::arange(6, at::kFloat)}};
  c.optimizer = {{{"w.exp_avg", at::ones({6})}}};
  c.rng = at::detail::getDefaultCPUGenerator().get_state();
  c.config_yaml = "train: {steps: 10}\n";
  write_checkpoint(dir, c);
  auto next = c;
  next.state.step = 2;
  next.model = {{"w", at::zeros({6})}};
  // The child writes step 2 and is killed right after the model file is complete.
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    write_checkpoint(dir, next, [](const std::string& name) {
      if (name == "model.safetensors") ::raise(SIGKILL);
    });
    ::_exit(0);  // not reached
  }
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
  // The half-written checkpoint exists only as a temp folder; the latest complete one is step 1.
  bool saw_temp = false;
  for (const auto& e : fs::directory_iterator(dir)) saw_temp |= e.path().filename().string().find(".tmp-") != std::string::npos;
  EXPECT_TRUE(saw_temp);
  const auto latest = latest_checkpoint(dir);
  ASSERT_TRUE(latest.has_value());
  EXPECT_EQ(latest->filename().string(), "step_00000001");
  const auto back = read_checkpoint(*latest);
  EXPECT_EQ(back.state.step, 1);
  EXPECT_TRUE(at::equal(back.model[0].second, c.model[0].second));
  EXPECT_TRUE(at::equal(back.rng, c.rng));
  // Pruning removes the dead writer's temp folder.
  prune_checkpoints(dir, 3);
  for (const auto& e : fs::directory_iterator(dir)) EXPECT_EQ(e.path().filename().string().find(".tmp-"), std::string::npos);
}

TEST(Trainer, CorruptCheckpointFilesAreNamed) {
  test::ScratchDir tmp;
  CheckpointContents c;
  c.state.step = 7;
  c.state.total_steps = 10;
  c.model = {{"w", at::ones({2})}};
  c.optimizer = {{{"w.exp_avg", at::ones({2})}}};
  c.rng = at::detail::getDefaultCPUGenerator().get_state();
  const auto folder = write_checkpoint(tmp.path(), c);
  auto expect_named = [&](const std::string& file, const std::string& problem) {
    try {
      read_checkpoint(folder);
      FAIL() << "expected an error naming " << file;
    } catch (const trig::Error& e) {
      EXPECT_NE(std::string(e.what()).find(file), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(problem), std::string::npos) << e.what();
    }
  };
  EXPECT_EQ(read_checkpoint(folder).state.step, 7);
  // The RNG state in the wrong dtype; a truncated optimizer file; a missing one.
  io::save_safetensors(folder / "rng.safetensors", {{"cpu", at::zeros({4}, at::kFloat)}});
  expect_named("rng.safetensors", "not uint8");
  io::save_safetensors(folder / "rng.safetensors", {{"cpu", c.rng}});
  const auto opt = io::read_file(folder / "optimizer.safetensors");
  io::write_file_atomic(folder / "optimizer.safetensors", opt.substr(0, opt.size() / 2));
  expect_named("optimizer.safetensors", "");
  fs::remove(folder / "optimizer.safetensors");
  expect_named("optimizer.safetensors", "");
  io::save_safetensors(folder / "optimizer.safetensors", c.optimizer[0]);
  // The weights being trained (written with train.ema): truncated, then read back whole.
  io::save_safetensors(folder / "train_weights.safetensors", c.model);
  EXPECT_EQ(read_checkpoint(folder).train_weights.size(), 1u);
  const auto weights = io::read_file(folder / "train_weights.safetensors");
  io::write_file_atomic(folder / "train_weights.safetensors", weights.substr(0, weights.size() - 3));
  expect_named("train_weights.safetensors", "");
  fs::remove(folder / "train_weights.safetensors");
  const std::string state = io::read_file(folder / "trainer_state.json");
  // A state file whose step disagrees with the folder name.
  io::write_file_atomic(folder / "trainer_state.json", std::string(io::read_file(folder / "trainer_state.json")).replace(
                                                           io::read_file(folder / "trainer_state.json").find("\"step\": 7"), 9, "\"step\": 8"));
  expect_named("trainer_state.json", "does not match the folder name");
  io::write_file_atomic(folder / "trainer_state.json", "{\"format_version\": 1, \"step\": \"seven\"}");
  try {
    read_checkpoint(folder);
    FAIL();
  } catch (const trig::Error& e) {
    EXPECT_NE(std::string(e.what()).find("trainer_state.json"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("step"), std::string::npos) << e.what();
  }
  // Integers written as floats: get<int64_t>() truncated 8.5 and took 1e20 out of range (UB, found by
  // fuzz_trainer_state_json); 2^63 is past int64.
  for (const char* total : {"10.0", "1e20", "9223372036854775808"}) {
    std::string bad = state;
    bad.replace(bad.find("\"total_steps\": 10"), 17, std::string("\"total_steps\": ") + total);
    io::write_file_atomic(folder / "trainer_state.json", bad);
    expect_named("trainer_state.json", std::string(total)[0] == '9' ? "is out of range" : "expected an integer, got a float");
  }
  io::write_file_atomic(folder / "trainer_state.json", state);
  EXPECT_EQ(read_checkpoint(folder).state.total_steps, 10);
  io::write_file_atomic(folder / "trainer_state.json", "{\"format_version\": 1, \"st");
  EXPECT_THROW(read_checkpoint(folder), trig::Error);
  fs::remove(folder / "trainer_state.json");
  EXPECT_FALSE(latest_checkpoint(tmp.path()).has_value()) << "a folder without its state file is not a checkpoint";
}

TEST(Trainer, NonFiniteBatchIsSkippedAndCounted) {
  test::ScratchDir tmp;
  Trainer t(make_config(20, "  max_nonfinite_steps: 2\n"), run_options(tmp.path()));
  auto loader = data::make_training_loader(read_options<data::DataOptions>(make_config(20), "data"));
  auto batch = data::collate({*loader->next()});
  const auto before = parameters_of(t);
  auto bad = batch;
  bad.images = batch.images.clone();
  bad.images.view({-1})[100] = std::numeric_limits<float>::quiet_NaN();
  const auto r = t.train_step({bad});
  EXPECT_TRUE(r.skipped);
  EXPECT_EQ(t.state().skipped_steps, 1);
  EXPECT_EQ(t.state().step, 1);
  const auto after = parameters_of(t);
  for (size_t i = 0; i < before.size(); ++i) EXPECT_TRUE(at::equal(before[i].second, after[i].second)) << before[i].first;
  // A good step resets the run of failures; two bad ones in a row abort with a clear error.
  EXPECT_FALSE(t.train_step({batch}).skipped);
  EXPECT_EQ(t.state().nonfinite_in_a_row, 0);
  t.train_step({bad});
  try {
    t.train_step({bad});
    FAIL() << "the second non-finite step in a row must abort";
  } catch (const trig::Error& e) {
    EXPECT_NE(std::string(e.what()).find("max_nonfinite_steps"), std::string::npos) << e.what();
  }
  EXPECT_EQ(t.state().skipped_steps, 3);
}

TEST(TrainConfigs, EveryRecipeParsesAndThePaperMixIsThePapers) {
  const auto dir = test::source_dir() / "configs/train";
  std::map<std::string, std::pair<model::ModelOptions, TrainOptions>> parsed;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path().extension() != ".yaml") continue;
    const auto cfg = Config::load(e.path().string());
    const auto m = read_options<model::ModelOptions>(cfg, "model");
    const auto t = read_options<TrainOptions>(cfg, "train");
    const auto d = read_options<data::DataOptions>(cfg, "data");
    EXPECT_FALSE(d.datasets.empty()) << e.path();
    parsed[e.path().stem().string()] = {m, t};
  }
  ASSERT_EQ(parsed.size(), 11u);
  // The causal fine-tune: the causal mode on, a window its clips evict from, the rig scale it needs.
  const auto& causal = parsed.at("synthetic_causal").first;
  EXPECT_TRUE(causal.causal.enabled);
  const auto causal_data = read_options<data::DataOptions>(Config::load((dir / "synthetic_causal.yaml").string()), "data");
  EXPECT_GE(causal_data.clip.frames, causal.causal.window + 3);  // timestamp K + 2 no longer sees timestamp 1
  EXPECT_EQ(causal.prior.scale, "rig");
  EXPECT_GT(causal.prior.traj_dropout, 0);
  EXPECT_GT(parsed.at("synthetic_causal").second.distill.camera, 0);
  // The long learning recipe is the short one for longer (docs/learning.md, "The two recipes").
  EXPECT_EQ(parsed.at("synthetic_learn_long").second.steps, 5000);
  EXPECT_FALSE(parsed.at("synthetic_learn").first.dpt.points);  // points from the depth (docs/learning.md)
  EXPECT_EQ(parsed.at("synthetic_learn").second.loss.point_weight, 0.0);
  EXPECT_EQ(parsed.at("synthetic_learn_long").second.optim.lr, parsed.at("synthetic_learn").second.optim.lr);
  // Paper, appendix "Training Details" and the dataset table.
  const auto cfg = Config::load((dir / "paper_mix.yaml").string());
  const auto& [m, t] = parsed.at("paper_mix");
  EXPECT_EQ(m.name, "trig_large");
  EXPECT_TRUE(m.backbone.frozen);
  EXPECT_EQ(t.steps, 40000);
  EXPECT_EQ(t.optim.lr, 1e-4);
  EXPECT_EQ(t.optim.weight_decay, 0.05);
  EXPECT_EQ(t.optim.beta1, 0.9);
  EXPECT_EQ(t.optim.beta2, 0.95);
  EXPECT_EQ(t.optim.pct_start, 0.1);
  EXPECT_EQ(t.optim.div_factor, 100.0);
  EXPECT_EQ(t.optim.final_div_factor, 100.0);
  EXPECT_EQ(t.optim.anneal, "cos");
  EXPECT_EQ(t.optim.clip_grad_norm, 1.0);
  EXPECT_TRUE(t.distributed.zero1);
  EXPECT_EQ(t.loss.pose, "decoupled");
  const auto d = read_options<data::DataOptions>(cfg, "data");
  std::vector<double> weights;
  for (const auto& ds : d.datasets) weights.push_back(ds.weight);
  EXPECT_EQ(weights, (std::vector<double>{6, 6, 5, 6, 77}));
  EXPECT_EQ(d.resize.width, 518);
  EXPECT_EQ(d.resize.height, 294);
  // Each ablation changes its one thing and keeps the recipe.
  EXPECT_EQ(parsed.at("ablation_vggt_pose_loss").second.loss.pose, "vggt");
  EXPECT_EQ(parsed.at("ablation_no_rig").first.schedule, "no_rig");
  EXPECT_EQ(parsed.at("ablation_frame_only").first.schedule, "frame_only");
  EXPECT_EQ(parsed.at("ablation_global_only").first.schedule, "global_only");
  EXPECT_EQ(parsed.at("ablation_rig3").first.rig_layers, (std::vector<int64_t>{0, 11, 23}));
  EXPECT_EQ(parsed.at("ablation_omnivggt_prior").first.prior.type, "entangled");
  for (const auto& [name, mt] : parsed) {
    if (name.rfind("ablation_", 0) != 0) continue;
    EXPECT_EQ(mt.second.steps, 40000) << name;
    EXPECT_EQ(mt.second.optim.lr, 1e-4) << name;
    EXPECT_EQ(mt.first.prior.dropout, m.prior.dropout) << name;
    EXPECT_EQ(mt.first.checkpoint_activations, m.checkpoint_activations) << name;
  }
}

// Overrides that point a recipe at the tests' shared scenes (2 cameras, 112×56, no plots).
std::string on_test_scenes(const fs::path& recipe, const std::string& extra = "") {
  return "_base_: " + recipe.string() +
         "\n"
         "data:\n"
         "  datasets: [{type: prepared, root: " + scenes_dir().string() + "}]\n"
         "  resize: {width: 112, height: 56}\n"
         "  loader: {workers: 1, prefetch: 1}\n"
         "val_data:\n"
         "  datasets: [{type: prepared, root: " + scenes_dir().string() + "}]\n"
         "  resize: {width: 112, height: 56}\n"
         "train: {plot: false, log_every: 1000}\n" + extra;
}

// The learning recipe and the miniature ablations (configs/train/synthetic_learn.yaml,
// configs/train/synthetic_ablation/, docs/learning.md): each parses, builds the model it names, and
// takes a finite optimizer step.
TEST(TrainConfigs, LearningRecipeAndAblationsBuildTheirModelAndStep) {
  struct Expect {
    std::string file, schedule, prior, pose_loss;
  };
  const std::vector<Expect> expected{{"synthetic_learn.yaml", "trig", "decoupled", "decoupled"},
                                     {"synthetic_learn_long.yaml", "trig", "decoupled", "decoupled"},
                                     {"synthetic_ablation/trig.yaml", "trig", "decoupled", "decoupled"},
                                     {"synthetic_ablation/vggt.yaml", "vggt", "decoupled", "decoupled"},
                                     {"synthetic_ablation/no_rig.yaml", "no_rig", "decoupled", "decoupled"},
                                     {"synthetic_ablation/frame_only.yaml", "frame_only", "decoupled", "decoupled"},
                                     {"synthetic_ablation/entangled.yaml", "trig", "entangled", "decoupled"},
                                     {"synthetic_ablation/no_prior.yaml", "trig", "none", "decoupled"},
                                     {"synthetic_ablation/vggt_pose_loss.yaml", "trig", "decoupled", "vggt"}};
  const auto dir = test::source_dir() / "configs/train";
  size_t files = 0;
  for (const auto& e : fs::directory_iterator(dir / "synthetic_ablation")) files += e.path().extension() == ".yaml";
  EXPECT_EQ(files + 2, expected.size()) << "a synthetic ablation config without an expectation here";
  test::ScratchDir tmp;
  for (const auto& e : expected) {
    const auto cfg = Config::from_string(on_test_scenes(dir / e.file), e.file);
    const auto m = read_options<model::ModelOptions>(cfg, "model");
    const auto t = read_options<TrainOptions>(cfg, "train");
    EXPECT_EQ(m.schedule, e.schedule) << e.file;
    EXPECT_EQ(m.prior.type, e.prior) << e.file;
    EXPECT_EQ(m.prior.scale, "rig") << e.file;
    EXPECT_EQ(t.loss.pose, e.pose_loss) << e.file;
    EXPECT_EQ(t.optim.lr, 2e-3) << e.file;  // the recipe's OneCycle peak (configs/train/synthetic_learn.yaml)
    Trainer trainer(cfg, run_options(tmp / fs::path(e.file).stem()));
    auto loader = data::make_training_loader(read_options<data::DataOptions>(cfg, "data"));
    const auto r = trainer.train_step({data::collate({*loader->next()})});
    EXPECT_FALSE(r.skipped) << e.file;
    EXPECT_TRUE(std::isfinite(r.terms.at("loss")) && r.terms.at("loss") > 0) << e.file;
    // The pose loss the config asks for: L_traj + L_rig, or VGGT's.
    EXPECT_EQ(r.terms.count("pose_traj"), e.pose_loss == "decoupled" ? 1u : 0u) << e.file;
    EXPECT_EQ(r.terms.count("pose_T"), e.pose_loss == "vggt" ? 1u : 0u) << e.file;
    // The recipes train no point head (their points come from the depth), so no point terms.
    EXPECT_FALSE(m.dpt.points) << e.file;
    EXPECT_EQ(r.terms.count("point_conf"), 0u) << e.file;
  }
  // The recipe with the geometric augmentations (trig/data/augment.h) on every clip also steps.
  auto cfg = Config::from_string(on_test_scenes(dir / "synthetic_learn.yaml"), "synthetic_learn.yaml");
  cfg.set("data.augment.flip_probability=1.0");
  cfg.set("data.augment.cameras=2");
  Trainer trainer(cfg, run_options(tmp / "augmented"));
  auto loader = data::make_training_loader(read_options<data::DataOptions>(cfg, "data"));
  const auto clip = *loader->next();
  const auto r = trainer.train_step({data::collate({clip})});
  EXPECT_FALSE(r.skipped);
  EXPECT_TRUE(std::isfinite(r.terms.at("loss")) && r.terms.at("loss") > 0);
}

// How much of the scene a depth map shows beyond the layout every view shares: with the mean over the
// views of log depth removed at each pixel from both the ground truth and the prediction (what a map
// that ignores the image, such as a smooth road layout, can express), 1 − Σ(r_gt − r_pred)² / Σ r_gt²
// over valid pixels. The same map for every view scores 0, the ground truth 1 (scripts/depth_figures.py
// computes it the same way). depth [S,H,W] (0 = invalid in gt).
double structure_beyond_layout(const at::Tensor& pred, const at::Tensor& gt) {
  const auto valid = (gt > 0).to(at::kDouble);
  const auto count = valid.sum(0, true).clamp_min(1);
  const auto residual = [&](const at::Tensor& d) {
    const auto l = at::log(d.clamp_min(1e-3).to(at::kDouble)) * valid;
    return (l - l.sum(0, true) / count) * valid;
  };
  const auto rg = residual(gt), rp = residual(pred);
  return 1 - ((rg - rp).pow(2).sum() / rg.pow(2).sum().clamp_min(1e-12)).item<double>();
}

// The tiny model, from random weights, fitted to one clip (2 frames × 2 cameras at 112×56 — 8×4
// patches a view — rig scale, no augmentation) for 120 steps. Its metric depth on that clip
// (normalised prediction × the prior's scale) must both be close (Abs Rel) and follow the scene:
// show the buildings and objects beyond the per-row road layout (structure_beyond_layout). Measured
// (docs/learning.md, "Fit first"): Abs Rel 0.87 -> 0.25 and structure 0.00 -> 0.36 after these 120
// steps (a 240-step schedule: Abs Rel 0.14). The structure bound holds only for a model that fits the
// image, not for the smooth layout a broken depth loss, gradient path or optimizer (or a model that
// ignores the image) leaves; the 40 steps this test used to run reached Abs Rel 0.40.
// The tiny model fits one clip: depth Abs Rel well under its start and structure beyond the layout (a
// map that ignores the image scores 0, the ground truth 1). `frames` of the 2-camera test scenes.
void expect_overfits_one_clip(int64_t frames) {
  test::ScratchDir tmp;
  auto cfg = Config::from_string(on_test_scenes(test::source_dir() / "configs/model/tiny.yaml",
                                                "model: {backbone: {frozen: false}, prior: {scale: rig}}\n"
                                                "train: {steps: 120, optim: {lr: 2.0e-3}}\n"),
                                 "overfit.yaml");
  cfg.set("data.clip.frames=" + std::to_string(frames));
  Trainer t(cfg, run_options(tmp.path()));
  auto loader = data::make_training_loader(read_options<data::DataOptions>(cfg, "data"));
  const auto batch = data::collate({*loader->next()});
  ASSERT_EQ(batch.depth.size(1), frames);
  const auto evaluate = [&] {
    t.model()->eval();
    at::NoGradGuard no_grad;
    const auto targets = make_targets(batch, LossOptions{}, c10::kCPU, "rig");
    const auto out = t.model()->forward(targets.images, targets.frames, targets.prior);
    const auto gt = batch.depth.reshape({-1, batch.depth.size(-2), batch.depth.size(-1)}).to(at::kFloat);
    const auto pred = out.metric_depth().reshape(gt.sizes()).to(at::kFloat);
    const auto valid = gt > 0;
    t.model()->train();
    return std::make_pair(((pred - gt).abs() / gt).masked_select(valid).mean().item<double>(), structure_beyond_layout(pred, gt));
  };
  const auto [before, structure_before] = evaluate();
  for (int i = 0; i < 120; ++i) ASSERT_FALSE(t.train_step({batch}).skipped) << "step " << i;
  const auto [after, structure] = evaluate();
  std::cout << "[overfit] " << frames << " frames x 2 cameras: depth Abs Rel on the clip: " << before << " -> " << after
            << "; structure beyond the layout " << structure_before << " -> " << structure << "\n";
  EXPECT_LT(after, 0.33);
  EXPECT_LT(after, 0.4 * before);
  EXPECT_GT(structure, 0.2);
  // The measure can fail: one map for every view (here the first view's ground truth) scores 0.
  const auto gt = batch.depth.reshape({-1, batch.depth.size(-2), batch.depth.size(-1)}).to(at::kFloat);
  EXPECT_NEAR(structure_beyond_layout(gt.narrow(0, 0, 1).expand_as(gt).clamp_min(1.0), gt), 0.0, 1e-9);
  EXPECT_NEAR(structure_beyond_layout(gt, gt), 1.0, 1e-9);
}

// The default tier: a 2-frame clip (4 views), half the views of the slow tier's, the same bounds.
TEST(Trainer, TinyModelOverfitsOneClip) { expect_overfits_one_clip(2); }

// The slow tier (ctest -L slow, scripts/test_slow.sh): the 4-frame clip.
TEST(SlowTrainer, TinyModelOverfitsOneClip) { expect_overfits_one_clip(4); }

TEST(Trainer, ConfigErrorsNameTheKey) {
  const auto text = config_text(5) + "trian: {steps: 3}\n";
  try {
    Trainer t(Config::from_string(text, "bad.yaml"), run_options("/tmp/unused"));
    FAIL();
  } catch (const trig::Error& e) {
    EXPECT_NE(std::string(e.what()).find("did you mean 'train'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("bad.yaml"), std::string::npos) << e.what();
  }
  EXPECT_THROW(Trainer(Config::from_string(config_text(5, "  max_nonfinite_steps: 0\n"), "bad.yaml"), run_options("/tmp/unused")), trig::Error);
}

#ifdef TRIG_TOOLS_DIR
// Runs a command; returns its exit status.
int run_command(const std::string& cmd) {
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

// A model trained with the trajectory always dropped (traj_dropout 1: the rig only) runs `trig_eval
// --prior rig` end to end: the prior mode is recorded and the pose metrics, the ego motion's length
// included, are finite (the rig fixes the scale, so they are metric).
TEST(TrainerTool, RigOnlyTrainedModelIsScoredWithThePriorRig) {
  test::ScratchDir tmp;
  auto text = config_text(2);
  const std::string model_line = "model: {prior: {dropout: 0.3}}";
  text.replace(text.find(model_line), model_line.size(), "model: {prior: {dropout: 0.0, scale: rig, traj_dropout: 1.0}}");
  Trainer trainer(Config::from_string(text, "rig_only.yaml"), run_options(tmp.path() / "run"));
  ASSERT_EQ(trainer.run().steps_done, 2);
  const auto ckpt = tmp.path() / "run" / "checkpoints" / "step_00000002";
  const auto out = tmp.path() / "eval";
  const std::string tool = std::string(TRIG_TOOLS_DIR) + "/trig_eval";
  const auto log = tmp.path() / "eval.txt";
  ASSERT_EQ(run_command(tool + " --threads 1 --config " + (tmp.path() / "run" / "config.yaml").string() + " --checkpoint " +
                        ckpt.string() + " --benchmark " + (test::source_dir() / "configs/eval/synthetic.yaml").string() + " --data-root " + scenes_dir().parent_path().string() +
                        " --set eval.root=" + scenes_dir().filename().string() +
                        " --set eval.clip_frames=2 --set eval.resize.width=112 --set eval.resize.height=56 --prior rig --output " +
                        out.string() + " > " + log.string() + " 2>&1"),
            0)
      << io::read_file(log);
  const auto r = nlohmann::json::parse(io::read_file(out / "results.json"));
  EXPECT_EQ(r["protocol"]["prior"], "rig");
  const auto& m = r["benchmarks"][0]["metrics"];
  for (const char* k : {"auc@30", "ego_t_m", "ego_len_pct", "abs_rel"}) {
    ASSERT_TRUE(m.contains(k) && m[k].is_number()) << k << ": " << m.dump();
    EXPECT_TRUE(std::isfinite(m[k].get<double>())) << k;
  }
  EXPECT_FALSE(m.contains("prior_auc@30")) << "a rig-only run has no trajectory prior to score";
}

TEST(TrainerTool, TrainsWritesLogsAndStopsCleanlyOnSigint) {
  test::ScratchDir tmp;
  const auto cfg = tmp.path() / "train.yaml";
  io::write_file_atomic(cfg, config_text(40));
  const std::string tool = std::string(TRIG_TOOLS_DIR) + "/trig_train";
  const auto out = tmp.path() / "run";
  // Start the tool, wait for its first metrics row, then send SIGINT.
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    ::execl(tool.c_str(), tool.c_str(), "--config", cfg.c_str(), "--output", out.c_str(), "--threads", "1", "--no-progress",
            "--set", "train.plot=true", "--set", "train.log_every=1", static_cast<char*>(nullptr));
    ::_exit(127);
  }
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  bool started = false;
  while (!started && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    std::ifstream f(out / "metrics.csv");
    std::string line;
    int lines = 0;
    while (std::getline(f, line)) ++lines;
    started = lines >= 2;
  }
  ASSERT_TRUE(started) << "trig_train wrote no metrics row within 120 s";
  ::kill(pid, SIGINT);
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  const auto latest = latest_checkpoint(out / "checkpoints");
  ASSERT_TRUE(latest.has_value()) << "SIGINT must leave a checkpoint";
  const auto state = read_checkpoint(*latest).state;
  EXPECT_GE(state.step, 1);
  EXPECT_LT(state.step, 40);
  EXPECT_TRUE(fs::exists(out / "loss_curve.png"));
  EXPECT_TRUE(fs::exists(out / "train.log"));
  bool events = false;
  for (const auto& e : fs::directory_iterator(out)) events |= e.path().filename().string().rfind("events.out.tfevents.", 0) == 0;
  EXPECT_TRUE(events);
  // Resume to the end with --stop-after to keep the test short: it continues from the checkpoint.
  EXPECT_EQ(run_command(tool + " --config " + cfg.string() + " --output " + out.string() + " --resume auto --no-progress --threads 1 " +
                        "--stop-after " + std::to_string(state.step + 1) + " > /dev/null 2>&1"),
            0);
  EXPECT_EQ(read_checkpoint(*latest_checkpoint(out / "checkpoints")).state.step, state.step + 1);
  // A bad config: one line, non-zero exit.
  EXPECT_NE(run_command(tool + " --config " + cfg.string() + " --set train.stepz=3 --output " + out.string() + " > /dev/null 2>&1"), 0);
}

// ---- several ranks: trig_train processes on loopback (Gloo) ----

// Starts `world` ranks of trig_train with `args`; each rank's output goes to <log_dir>/rank<r>.log.
std::vector<pid_t> start_ranks(int world, const std::vector<std::string>& args, const fs::path& log_dir) {
  const std::string tool = std::string(TRIG_TOOLS_DIR) + "/trig_train";
  const int port = test::free_port();
  fs::create_directories(log_dir);
  std::vector<pid_t> pids;
  for (int r = 0; r < world; ++r) {
    auto env = test::environment_without_launcher();
    if (world > 1) {
      for (const auto& kv : {"RANK=" + std::to_string(r), "WORLD_SIZE=" + std::to_string(world), "LOCAL_RANK=" + std::to_string(r),
                             std::string("MASTER_ADDR=127.0.0.1"), "MASTER_PORT=" + std::to_string(port)})
        env.push_back(kv);
    }
    pids.push_back(test::spawn_process(tool, args, env, log_dir / ("rank" + std::to_string(r) + ".log")));
  }
  return pids;
}

// Waits for every pid (at most `limit`, then kills the rest); returns the exit codes (-1: killed/signalled).
std::vector<int> wait_ranks(const std::vector<pid_t>& pids, std::chrono::seconds limit) {
  std::vector<int> codes(pids.size(), -2);
  const auto deadline = std::chrono::steady_clock::now() + limit;
  size_t done = 0;
  while (done < pids.size() && std::chrono::steady_clock::now() < deadline) {
    for (size_t i = 0; i < pids.size(); ++i) {
      if (codes[i] != -2) continue;
      int status = 0;
      if (::waitpid(pids[i], &status, WNOHANG) == pids[i]) {
        codes[i] = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
        ++done;
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  for (size_t i = 0; i < pids.size(); ++i) {
    if (codes[i] != -2) continue;
    ::kill(pids[i], SIGKILL);
    ::waitpid(pids[i], nullptr, 0);
    codes[i] = -3;  // timed out
  }
  return codes;
}

// Runs a training job on `world` ranks and returns the final weights.
io::NamedTensors train_job(int world, const fs::path& cfg, const fs::path& out, const std::vector<std::string>& extra) {
  std::vector<std::string> args{"--config", cfg.string(), "--output", out.string(), "--no-progress", "--threads", "1"};
  args.insert(args.end(), extra.begin(), extra.end());
  const auto codes = wait_ranks(start_ranks(world, args, out / "logs"), std::chrono::seconds(240));
  for (int r = 0; r < world; ++r)
    EXPECT_EQ(codes[r], 0) << "rank " << r << ":\n" << test::read_text(out / "logs" / ("rank" + std::to_string(r) + ".log"));
  const auto latest = latest_checkpoint(out / "checkpoints");
  if (!latest) return {};
  return model::read_weights(*latest);
}

double max_relative_difference(const io::NamedTensors& a, const io::NamedTensors& b) {
  EXPECT_EQ(a.size(), b.size());
  double worst = 0;
  for (size_t i = 0; i < std::min(a.size(), b.size()); ++i) {
    EXPECT_EQ(a[i].first, b[i].first);
    const auto d = (a[i].second.to(at::kDouble) - b[i].second.to(at::kDouble)).abs();
    const auto scale = a[i].second.to(at::kDouble).abs().clamp_min(1.0);
    worst = std::max(worst, (d / scale).max().item<double>());
  }
  return worst;
}

TEST(TrainerDistributed, TwoRanksEqualOneRankWithAndWithoutZero1) {
  test::ScratchDir tmp;
  const auto cfg = tmp.path() / "train.yaml";
  io::write_file_atomic(cfg, config_text(4, "  distributed: {timeout_s: 60}\n"));
  // The same global batch: one rank accumulating 2 clips, or 2 ranks with one clip each.
  const std::vector<std::string> common{"--set", "train.optim.pct_start=0.5", "--set", "model.prior.dropout=0"};
  auto with = [&](std::vector<std::string> v) {
    v.insert(v.begin(), common.begin(), common.end());
    return v;
  };
  const auto one = train_job(1, cfg, tmp.path() / "one", with({"--set", "train.batch_size=1", "--set", "train.accumulation=2"}));
  const auto dp = train_job(2, cfg, tmp.path() / "dp", with({"--set", "train.batch_size=2", "--set", "train.accumulation=1"}));
  const auto zero = train_job(2, cfg, tmp.path() / "zero",
                              with({"--set", "train.batch_size=2", "--set", "train.accumulation=1", "--set", "train.distributed.zero1=true"}));
  ASSERT_FALSE(one.empty());
  ASSERT_FALSE(dp.empty());
  ASSERT_FALSE(zero.empty());
  const double d_dp = max_relative_difference(one, dp), d_zero = max_relative_difference(one, zero);
  std::printf("1 rank vs 2 ranks after 4 steps: max relative parameter difference %.3g (data parallel), %.3g (ZeRO-1)\n", d_dp, d_zero);
  EXPECT_LE(d_dp, 1e-5);
  // ZeRO-1 sums the clipping norm from per-shard partial sums (another summation order), and AdamW
  // turns that rounding into relative differences of order 1e-5 after 4 steps (1.04e-5 measured once
  // the camera head detached its running pose sum as VGGT does; data parallel measures 0).
  EXPECT_LE(d_zero, 3e-5);
  EXPECT_TRUE(fs::exists(tmp.path() / "zero" / "checkpoints" / "step_00000004" / "optimizer.rank1-of-2.safetensors"));

  // Resume in both modes: 2 steps, stop, resume to 4 = the uninterrupted 2-rank runs.
  for (const auto& [mode, reference] : {std::make_pair(std::string("false"), dp), std::make_pair(std::string("true"), zero)}) {
    const auto out = tmp.path() / ("resume_" + mode);
    const auto args = with({"--set", "train.batch_size=2", "--set", "train.accumulation=1", "--set", "train.distributed.zero1=" + mode});
    auto first = args;
    first.insert(first.end(), {"--stop-after", "2"});
    train_job(2, cfg, out, first);
    auto second = args;
    second.insert(second.end(), {"--resume", "auto"});
    const auto resumed = train_job(2, cfg, out, second);
    const double d = max_relative_difference(reference, resumed);
    std::printf("2 ranks, zero1=%s: resumed (2 + 2 steps) vs uninterrupted: max relative difference %.3g\n", mode.c_str(), d);
    EXPECT_LE(d, 1e-6) << "zero1=" << mode;
  }
  // Another world size is refused with a clear message.
  const auto out = tmp.path() / "resume_false";
  const auto codes = wait_ranks(start_ranks(1, {"--config", cfg.string(), "--output", out.string(), "--resume", "auto", "--no-progress",
                                                "--set", "train.optim.pct_start=0.5", "--set", "model.prior.dropout=0"},
                                            out / "logs1"),
                                std::chrono::seconds(60));
  EXPECT_NE(codes[0], 0);
  EXPECT_NE(test::read_text(out / "logs1" / "rank0.log").find("written by 2 rank(s)"), std::string::npos) << test::read_text(out / "logs1" / "rank0.log");
}

TEST(TrainerDistributed, LaunchLocalScriptStartsTheRanks) {
  test::ScratchDir tmp;
  const auto cfg = tmp.path() / "train.yaml";
  io::write_file_atomic(cfg, config_text(2, "  distributed: {timeout_s: 60}\n"));
  const std::string launch = "TRIG_TRAIN=" + std::string(TRIG_TOOLS_DIR) + "/trig_train MASTER_PORT=" + std::to_string(test::free_port()) +
                             " bash " + (test::source_dir() / "scripts/launch_local.sh").string() + " 2 --config " + cfg.string() +
                             " --no-progress --set train.optim.pct_start=0.75 --set train.accumulation=1 ";
  const auto out = tmp.path() / "run";
  EXPECT_EQ(run_command(launch + "--output " + out.string() + " --set train.batch_size=2 > " + (tmp.path() / "ok.log").string() + " 2>&1"), 0)
      << test::read_text(tmp.path() / "ok.log");
  const auto latest = latest_checkpoint(out / "checkpoints");
  ASSERT_TRUE(latest.has_value());
  EXPECT_EQ(read_checkpoint(*latest).state.world_size, 2);
  EXPECT_TRUE(fs::exists(out / "rank1.log"));
  // A failing rank (a global batch of 3 does not split over 2 ranks) makes the script fail.
  EXPECT_NE(run_command(launch + "--output " + (tmp.path() / "bad").string() + " --set train.batch_size=3 > /dev/null 2>&1"), 0);
}

// torchrun's rule: the first rank to fail, whichever it is, ends the job. Rank 1 runs through a
// wrapper that ends it: SIGKILL at once (before the rendezvous), SIGKILL a few seconds into a long
// run, or an exception at start (a config error only rank 1 gets). The launcher must stop rank 0 and
// return non-zero within 10 s of rank 1's end.
void expect_launcher_stops_the_job(const std::string& how) {
  test::ScratchDir tmp;
  const auto cfg = tmp.path() / "train.yaml";
  io::write_file_atomic(cfg, config_text(200, ""));
  const auto ended_at = tmp.path() / "ended_at";
  const std::string stamp = "date +%s.%N > " + ended_at.string();
  const std::string train = std::string(TRIG_TOOLS_DIR) + "/trig_train";
  std::string rank1;
  if (how == "kill_at_start") rank1 = stamp + "; kill -9 $$";
  if (how == "kill_mid_run") rank1 = "(sleep 4; " + stamp + "; kill -9 $$) &";
  if (how == "throw_at_start") rank1 = train + " \"$@\" --set train.steps=-1; " + stamp + "; exit 1";
  const auto wrapper = tmp.path() / "train_wrapper.sh";
  io::write_file_atomic(wrapper, "#!/usr/bin/env bash\nif [[ $RANK == 1 ]]; then " + rank1 + "\nfi\nexec " + train + " \"$@\"\n");
  fs::permissions(wrapper, fs::perms::owner_all);
  const std::string launch = "TRIG_TRAIN=" + wrapper.string() + " MASTER_PORT=" + std::to_string(test::free_port()) + " bash " +
                             (test::source_dir() / "scripts/launch_local.sh").string() + " 2 --config " + cfg.string() +
                             " --no-progress --threads 1 --set train.batch_size=2 --set train.accumulation=1 --output " +
                             (tmp.path() / "run").string() + " > " + (tmp.path() / "launch.log").string() + " 2>&1";
  const int status = run_command(launch);
  const auto done = std::chrono::system_clock::now();
  const auto log = test::read_text(tmp.path() / "launch.log");
  ASSERT_TRUE(fs::exists(ended_at)) << how << ": rank 1 did not end (the job ended first?)\n" << log;
  const double ended = std::stod(test::read_text(ended_at));
  const double waited = std::chrono::duration<double>(done.time_since_epoch()).count() - ended;
  std::printf("%s: the launcher returned status %d %.1f s after rank 1 ended\n", how.c_str(), status, waited);
  EXPECT_NE(status, 0) << how << "\n" << log;
  EXPECT_LT(waited, 10.0) << how << "\n" << log;
  EXPECT_NE(log.find("rank 1 exited with status"), std::string::npos) << how << "\n" << log;
}

TEST(TrainerDistributed, LaunchLocalStopsTheJobWhenAnyRankDies) {
  for (const char* how : {"kill_at_start", "kill_mid_run", "throw_at_start"}) expect_launcher_stops_the_job(how);
}

// A signal to the launcher (Ctrl-C, scancel) reaches every rank, the launcher waits for them (SIGKILL
// after the grace period for a rank that ignores it) and exits 128 + the signal, never 0. The ranks are
// stand-ins (no training), so this checks the launcher alone.
TEST(TrainerDistributed, InterruptedLauncherStopsEveryRankAndFails) {
  for (const int sig : {SIGINT, SIGTERM}) {
    for (const bool stubborn : {false, true}) {
      test::ScratchDir tmp;
      const auto pids = tmp.path() / "pids";
      const auto rank = tmp.path() / "rank.sh";
      // Rank 1 of the stubborn run ignores INT and TERM, so only the launcher's SIGKILL ends it.
      io::write_file_atomic(rank, "#!/usr/bin/env bash\necho $$ >> " + pids.string() + "\n" +
                                      (stubborn ? "if [[ $RANK == 1 ]]; then trap '' INT TERM; fi\n" : "") +
                                      "sleep 60 & wait; sleep 60 & wait\n");
      fs::permissions(rank, fs::perms::owner_all);
      auto env = test::environment_without_launcher();
      env.push_back("TRIG_TRAIN=" + rank.string());
      env.push_back("TRIG_STOP_GRACE_S=1");
      const pid_t pid = test::spawn_process("/bin/bash", {(test::source_dir() / "scripts/launch_local.sh").string(), "2",
                                                          "--output", (tmp.path() / "run").string()},
                                            env, tmp.path() / "launch.log");
      ASSERT_GT(pid, 0);
      for (int i = 0; i < 100 && test::read_text(pids).size() < 4; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
      std::this_thread::sleep_for(std::chrono::milliseconds(200));  // the launcher reaches its wait
      ::kill(pid, sig);
      int status = 0;
      ASSERT_EQ(::waitpid(pid, &status, 0), pid);
      const auto log = test::read_text(tmp.path() / "launch.log");
      ASSERT_TRUE(WIFEXITED(status)) << log;
      EXPECT_EQ(WEXITSTATUS(status), 128 + sig) << "signal " << sig << (stubborn ? ", stubborn rank\n" : "\n") << log;
      std::istringstream ids(test::read_text(pids));
      int n = 0;
      for (pid_t p; ids >> p; ++n) EXPECT_NE(::kill(p, 0), 0) << "rank pid " << p << " outlived the launcher\n" << log;
      EXPECT_EQ(n, 2) << log;
    }
  }
}

// The default collective timeout (300 s) stays: the survivor must notice the dead rank by itself
// (liveness on the store backend, the closed connection on Gloo) within 10 s.
TEST(TrainerDistributed, KilledRankMakesTheOtherFailNotHang) {
  test::ScratchDir tmp;
  const auto cfg = tmp.path() / "train.yaml";
  io::write_file_atomic(cfg, config_text(200, ""));
  const auto out = tmp.path() / "run";
  const auto pids = start_ranks(2, {"--config", cfg.string(), "--output", out.string(), "--no-progress", "--threads", "1", "--set",
                                    "train.batch_size=2", "--set", "train.accumulation=1", "--set", "train.checkpoint_every=1000"},
                                out / "logs");
  // Wait for the first step, then kill rank 1.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  while (std::chrono::steady_clock::now() < deadline && test::read_text(out / "metrics.csv").find("\n0,") == std::string::npos)
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  ::kill(pids[1], SIGKILL);
  const auto t0 = std::chrono::steady_clock::now();
  const auto codes = wait_ranks({pids[0]}, std::chrono::seconds(60));
  const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ::waitpid(pids[1], nullptr, 0);
  const auto log = test::read_text(out / "logs" / "rank0.log");
  EXPECT_GT(codes[0], 0) << "rank 0 must exit with an error, not hang or be killed\n" << log;
  std::printf("rank 1 killed: rank 0 exited with status %d after %.1f s (timeout 300 s)\n", codes[0], waited);
  EXPECT_LT(waited, 10.0);
  EXPECT_NE(log.find("rank 0 of 2"), std::string::npos) << log;
}
#endif

}  // namespace
}  // namespace trig::train
