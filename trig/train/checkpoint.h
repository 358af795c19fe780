#pragma once
// Training checkpoints (DESIGN §7): complete and atomic.
//
//   <run>/checkpoints/step_00000100/
//     model.safetensors        the model's state dict (what trig_eval / trig_infer / trig_export load);
//                              with train.ema, the weights' moving average
//     train_weights.safetensors  with train.ema only: the weights being trained (resume reads them)
//     optimizer.safetensors    AdamW state (ZeRO-1: optimizer.rank<r>-of-<n>.safetensors, one per shard)
//     rng.safetensors          LibTorch's CPU generator state ("cpu")
//     trainer_state.json       step, sampler position, counters, world size, schedule settings
//     config.yaml              the resolved config of the run
//
// A checkpoint is written into "step_XXXXXXXX.tmp-<pid>", every file fsynced, then the folder is
// renamed into place and its parent fsynced: a process killed at any point leaves either the
// complete new checkpoint or none, and never touches the previous ones.

#include <ATen/ATen.h>

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "trig/io/safetensors.h"

namespace trig::train {

struct TrainState {
  int64_t step = 0;     // optimizer steps completed
  int64_t samples = 0;  // index of the next sample of the training stream (the loader position)
  int64_t skipped_steps = 0;       // steps skipped for a non-finite loss or gradient, in all
  int64_t nonfinite_in_a_row = 0;  // consecutive skipped steps at the time of saving
  int64_t total_steps = 0;         // the schedule's length (a resume with another length is refused)
  int64_t world_size = 1;
  bool zero1 = false;
  double elapsed_seconds = 0;
};

struct CheckpointContents {
  TrainState state;
  io::NamedTensors model;
  // With train.ema: the weights being trained (model then holds their average); empty otherwise.
  io::NamedTensors train_weights;
  // One entry without ZeRO-1; world_size entries (rank order) with it.
  std::vector<io::NamedTensors> optimizer;
  at::Tensor rng;  // uint8, at::Generator::get_state()
  std::string config_yaml;
};

// The folder name of step k: "step_%08d".
std::string checkpoint_name(int64_t step);

// Writes the checkpoint of `contents.state.step` under `checkpoints_dir` and returns its folder.
// `after_file(name)` is called after each file is complete (tests use it to kill the writer midway).
std::filesystem::path write_checkpoint(const std::filesystem::path& checkpoints_dir, const CheckpointContents& contents,
                                       const std::function<void(const std::string&)>& after_file = {});

// Reads a checkpoint folder. Strict: a missing or malformed file is a trig::Error naming it.
CheckpointContents read_checkpoint(const std::filesystem::path& folder);

// The complete checkpoint with the highest step under `checkpoints_dir` (unfinished ".tmp-" folders
// are ignored), or nullopt.
std::optional<std::filesystem::path> latest_checkpoint(const std::filesystem::path& checkpoints_dir);

// Removes all but the newest `keep` complete checkpoints, and stale ".tmp-" folders of dead writers.
void prune_checkpoints(const std::filesystem::path& checkpoints_dir, int64_t keep);

}  // namespace trig::train
