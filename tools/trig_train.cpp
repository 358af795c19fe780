// trig_train: train a TRIG model from a YAML config (trig/train/trainer.h, DESIGN §7b).
//
//   trig_train --config configs/train/synthetic_tiny.yaml --output runs/tiny
//   trig_train --config configs/train/synthetic_tiny.yaml --output runs/tiny --resume auto
//   trig_train --config configs/train/paper_mix.yaml --set train.steps=100 --set data.loader.workers=8
//
// SIGINT / SIGTERM: the current step finishes, a checkpoint is written and the tool exits 0; run the
// same command with --resume auto to continue exactly where it stopped.
//
// Several processes (data parallel, optionally ZeRO-1): one process per rank with RANK, WORLD_SIZE,
// LOCAL_RANK, MASTER_ADDR, MASTER_PORT set (torchrun / SLURM conventions; scripts/launch_local.sh N
// starts N local ranks). Only rank 0 logs and writes; see docs/distributed.md.

#include "tools/common/cli.h"
#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/core/log.h"
#include "trig/train/distributed.h"
#include "trig/train/trainer.h"

int main(int argc, char** argv) {
  CLI::App app{"Train a TRIG model", "trig_train"};
  trig::tools::CommonArgs common;
  trig::tools::add_common_options(app, common);
  std::string config_path, output = "runs/train", resume;
  std::vector<std::string> overrides;
  int64_t stop_after = -1;
  bool no_progress = false;
  app.add_option("--config", config_path, "Training config (model:, data:, [val_data:], train:)")->required();
  app.add_option("--set", overrides, "Override a config key, e.g. --set train.steps=100 (repeatable)");
  app.add_option("--output", output, "Run folder: metrics.csv, events, checkpoints/, train.log, loss_curve.png")->capture_default_str();
  app.add_option("--resume", resume, "auto (latest checkpoint in --output, fresh if none) or a checkpoint folder");
  app.add_option("--stop-after", stop_after, "Stop with a checkpoint once this many steps are done (the schedule keeps train.steps)");
  app.add_flag("--no-progress", no_progress, "No console progress bar (log lines only)");
  return trig::tools::run_tool(app, common, argc, argv, [&](c10::Device device) {
    const auto config = trig::Config::load(config_path, overrides);
    const auto env = trig::train::DistributedEnv::from_environment();
    std::filesystem::create_directories(output);
    if (env.rank == 0 && common.log_file.empty()) {
      // The run's own log file next to its metrics (console output stays as it is).
      trig::init_logging({common.log_level, (std::filesystem::path(output) / "train.log").string()});
    }
    if (env.rank != 0) spdlog::set_level(spdlog::level::warn);  // rank 0 speaks for the job
    trig::train::RunOptions run;
    if (env.distributed()) {
      // One GPU per local rank; CPU ranks share the machine.
      if (device.is_cuda()) device = c10::Device(c10::kCUDA, static_cast<c10::DeviceIndex>(env.local_rank));
      const auto dist = trig::read_options<trig::train::TrainOptions>(config, "train").distributed;
      const auto ms = [](double s) { return std::chrono::milliseconds(static_cast<int64_t>(s * 1000)); };
      run.communicator = trig::train::Communicator::create(env, device, ms(dist.timeout_s), false, ms(dist.liveness_s));
      spdlog::info("rank {} of {} ({}), {} at {}:{}", env.rank, env.world_size, run.communicator->backend_name(), device.str(),
                   env.master_addr, env.master_port);
    }
    run.output = output;
    run.resume = resume;
    run.device = device;
    run.stop_after = stop_after;
    run.progress = !no_progress;
    trig::train::Trainer trainer(config, run);
    trig::train::Trainer::install_signal_handlers();
    const auto result = trainer.run();
    if (result.last_checkpoint.empty() && !result.interrupted) {
      spdlog::info("nothing to do: the run in {} is already complete at step {}", output, result.steps_done);
      return 0;
    }
    spdlog::info("{} at step {}/{} ({} skipped); checkpoint {}", result.interrupted ? "stopped" : "finished", result.steps_done,
                 trainer.options().steps, result.skipped_steps, result.last_checkpoint.string());
    return 0;
  });
}
