#pragma once
// The trainer behind `trig_train` (DESIGN §7, §7b). A training config has four sections:
//   model:     configs/model/*.yaml (trig::model::ModelOptions)
//   data:      the training stream (trig::data::DataOptions)
//   val_data:  optional; the validation clips (every clip once, in order)
//   train:     TrainOptions below, with loss: (LossOptions) and optim: (OptimOptions)
//
// One optimizer step = `accumulation` micro-batches of `batch_size` clips. The run writes into its
// output folder: train.log (spdlog), metrics.csv (one row per step: every loss term, lr, grad norm,
// time; validation rows too), TensorBoard event files (the same scalars), checkpoints/step_XXXXXXXX/
// (checkpoint.h) and loss_curve.png. A run resumed from a checkpoint continues exactly: on CPU the
// losses and parameters are bit-identical to those of an uninterrupted run.

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "trig/core/config.h"
#include "trig/data/pipeline.h"
#include "trig/model/trig_model.h"
#include "trig/train/checkpoint.h"
#include "trig/train/losses.h"
#include "trig/train/optim.h"

namespace trig::train {

// `train.distributed`: multi-process data parallel (see docs/distributed.md).
struct DistributedOptions {
  bool zero1 = false;         // shard the AdamW state across ranks (DeepSpeed ZeRO stage 1)
  int64_t bucket_mb = 25;     // gradient all-reduce bucket size
  double timeout_s = 300;     // a collective waiting longer than this fails (a peer alive but stuck)
  double liveness_s = 5;      // store backend: a peer without a heartbeat for this long is dead
  template <class V>
  void visit(V&& v) {
    v("zero1", zero1);
    v("bucket_mb", bucket_mb);
    v("timeout_s", timeout_s);
    v("liveness_s", liveness_s);
  }
  void check() const;
};

// `train.distill`: a distillation term against a frozen teacher (StreamVGGT's recipe for its causal
// model: camera ×20, depth ×20, points ×10, dust3r/losses.py DistillLoss). The teacher is this config's
// model with the causal mode off (the non-causal checkpoint the student starts from), run on the same
// clip with the same prior; the terms are the mean L1 between the student's and the teacher's last
// pose encoding, depth and point map (normalised units: the same rig scale on both sides).
struct DistillOptions {
  std::string teacher;  // weights of the non-causal teacher; "" = no distillation
  double camera = 20.0, depth = 20.0, points = 10.0;
  template <class V>
  void visit(V&& v) {
    v("teacher", teacher);
    v("camera", camera);
    v("depth", depth);
    v("points", points);
  }
  bool enabled() const { return !teacher.empty(); }
};

// Drifting trajectory priors (docs/learning.md, "Drifting priors"; geometry::drift_cam_from_ref): with
// `probability` per clip, the ego trajectory of the prior (not the targets) is drifted by a scale bias
// drawn in [0, scale_pct] % and a heading drift in [0, heading_deg_per_100m] °/100 m, with random
// signs, so that the model learns to correct a drifting odometry instead of copying it. Needs
// model.prior.scale: rig (the drift must not move the scale the targets are divided by).
struct PriorDriftOptions {
  double probability = 0.0;
  double scale_pct = 5.0;
  double heading_deg_per_100m = 1.0;
  template <class V>
  void visit(V&& v) {
    v("probability", probability);
    v("scale_pct", scale_pct);
    v("heading_deg_per_100m", heading_deg_per_100m);
  }
  bool enabled() const { return probability > 0; }
};

struct TrainOptions {
  int64_t steps = 1000;        // optimizer steps (the OneCycle length)
  int64_t batch_size = 1;      // clips per micro-batch (global: across all ranks)
  int64_t accumulation = 1;    // micro-batches per optimizer step
  int64_t seed = 0;            // model initialisation and LibTorch's generator (prior dropout)
  std::string init;            // weights to start from; "" = random initialisation
  std::string init_from = "native";  // native (our state dict / a checkpoint) | vggt | dinov2 | omnivggt
  int64_t log_every = 10;      // console / train.log line every N steps (CSV and TensorBoard: every step)
  int64_t val_every = 0;       // 0 = no validation
  int64_t val_clips = 8;       // clips of val_data per validation (0 = all)
  int64_t checkpoint_every = 500;
  int64_t keep_checkpoints = 3;
  int64_t max_nonfinite_steps = 5;  // abort after this many skipped steps in a row
  bool bf16 = true;            // bf16 autocast on CUDA (no effect on CPU)
  bool plot = true;            // loss_curve.png from metrics.csv at the end
  LossOptions loss;
  OptimOptions optim;
  DistributedOptions distributed;
  DistillOptions distill;
  PriorDriftOptions prior_drift;
  EmaOptions ema;
  template <class V>
  void visit(V&& v) {
    v("steps", steps);
    v("batch_size", batch_size);
    v("accumulation", accumulation);
    v("seed", seed);
    v("init", init);
    v("init_from", init_from);
    v("log_every", log_every);
    v("val_every", val_every);
    v("val_clips", val_clips);
    v("checkpoint_every", checkpoint_every);
    v("keep_checkpoints", keep_checkpoints);
    v("max_nonfinite_steps", max_nonfinite_steps);
    v("bf16", bf16);
    v("plot", plot);
    v("loss", loss);
    v("optim", optim);
    v("distributed", distributed);
    v("distill", distill);
    v("prior_drift", prior_drift);
    v("ema", ema);
  }
  void check() const;
};

class Communicator;

struct RunOptions {
  std::filesystem::path output = "runs/train";
  std::string resume;             // "" = fresh; "auto" = latest checkpoint in output (fresh if none); or a folder
  c10::Device device = c10::kCPU;
  int64_t stop_after = -1;        // stop (with a checkpoint) once this many steps are done; -1 = run to the end
  bool progress = true;           // the console progress bar (rank 0)
  std::shared_ptr<Communicator> communicator;  // null = single process
};

struct StepResult {
  bool skipped = false;  // non-finite loss or gradient
  std::map<std::string, double> terms;  // loss terms (mean over micro-batches)
  double grad_norm = 0;
  double lr = 0;
};

// Where the training loop's wall time went: seconds summed over the steps run in this process
// (Trainer::run logs the per-step means at the end; docs/learning.md).
struct StepTimes {
  double data = 0;         // waiting for the loader, and collation
  double forward = 0;      // training targets and the model's forward
  double loss = 0;         // compute_losses and reading the terms
  double backward = 0;
  double optimizer = 0;    // gradient clipping (with its all-reduce when distributed) and AdamW
  double validation = 0;
  double bookkeeping = 0;  // metrics.csv, TensorBoard, console, checkpoints
  int64_t steps = 0;
};

struct RunResult {
  int64_t steps_done = 0;        // total optimizer steps completed (incl. before a resume)
  int64_t skipped_steps = 0;
  bool interrupted = false;      // SIGINT / SIGTERM / stop_after
  std::filesystem::path last_checkpoint;
  std::vector<double> losses;    // the loss of every step run in this process (NaN for skipped ones)
  StepTimes times;
};

class Trainer {
 public:
  Trainer(const Config& config, RunOptions run);
  ~Trainer();

  RunResult run();

  // One optimizer step on these micro-batches (the loop calls it; tests call it directly).
  StepResult train_step(const std::vector<data::Batch>& micro_batches);

  model::TrigModel& model() { return model_; }
  const TrainState& state() const { return state_; }
  const TrainOptions& options() const { return options_; }
  // Names of the loss terms this config produces (the metrics.csv columns).
  std::vector<std::string> loss_term_names() const;

  // Asks the running loop to save a checkpoint and return (async-signal-safe).
  static void request_stop();
  // Installs SIGINT / SIGTERM handlers that call request_stop().
  static void install_signal_handlers();

 private:
  void resume_from(const std::filesystem::path& folder);
  // Every rank calls it (ZeRO-1 shards and RNG states are gathered); rank 0 writes. Returns the folder.
  std::filesystem::path save_checkpoint();
  bool distributed() const;
  void setup_zero1();
  // Gradients: averaged over ranks (all-reduce, or reduce-scatter into this rank's ZeRO-1 shard), then
  // clipped; returns the global norm before clipping.
  double synchronise_and_clip_gradients();
  void all_gather_parameters();  // ZeRO-1: every rank's updated shard to all ranks
  void broadcast_model();
  std::map<std::string, double> validate();
  // `outputs`, when given, receives the model's outputs (validation metrics).
  at::Tensor forward_loss(const data::Batch& batch, std::map<std::string, double>& sums, int64_t micro_batches,
                          model::ModelOutputs* outputs = nullptr);

  Config config_;
  RunOptions run_;
  TrainOptions options_;
  model::ModelOptions model_options_;
  data::DataOptions data_options_;
  std::optional<data::DataOptions> val_options_;
  model::TrigModel model_{nullptr};
  model::TrigModel teacher_{nullptr};  // train.distill
  std::vector<NamedParameter> parameters_;
  std::unique_ptr<AdamW> optimizer_;
  std::unique_ptr<WeightEma> ema_;  // train.ema; null when off
  std::unique_ptr<LearningRateSchedule> schedule_;
  TrainState state_;
  bool is_root_ = true;
  std::shared_ptr<Communicator> comm_;
  bool stop_agreed_ = false;  // a stop request seen by any rank (agreed at each step)
  StepTimes times_;           // train_step and run() add to it
  // ZeRO-1: parameter i covers [offsets_[i], offsets_[i] + numel) of the flat index space, which is
  // split into world_size shards of shard_length_ elements (the last zero-padded).
  std::vector<int64_t> offsets_;
  int64_t flat_length_ = 0, shard_length_ = 0;
  std::vector<int64_t> slice_starts_;  // flat index of each of this rank's optimizer slices
};

}  // namespace trig::train
