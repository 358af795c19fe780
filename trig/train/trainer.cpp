#include "trig/train/trainer.h"

#include <ATen/CPUGeneratorImpl.h>
#include <ATen/core/grad_mode.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <limits>

#include "trig/core/compat.h"
#include "trig/core/error.h"
#include "trig/core/log.h"
#include "trig/eval/metrics.h"
#include "trig/geometry/odometry_drift.h"
#include "trig/geometry/pose_encoding.h"
#include "trig/model/weights.h"
#include "trig/train/distributed.h"
#include "trig/train/scalar_log.h"

namespace trig::train {
namespace fs = std::filesystem;
namespace {

std::atomic<bool> g_stop_requested{false};

using Clock = std::chrono::steady_clock;
double seconds_between(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

extern "C" void on_stop_signal(int) { g_stop_requested.store(true); }

const std::vector<std::string> kSections = {"model", "data", "val_data", "train"};

void check_sections(const Config& config) {
  for (const auto& kv : config.root()) {
    const auto key = kv.first.as<std::string>();
    if (std::find(kSections.begin(), kSections.end(), key) != kSections.end()) continue;
    const auto near = nearest_key(key, kSections);
    TRIG_FAIL(config.origin(key), key, "unknown section of a training config (expected model, data, val_data, train)",
              near.empty() ? "" : "; did you mean '" + near + "'?");
  }
  TRIG_CHECK(config.has("model"), config.name(), "model", "a training config needs a model: section");
  TRIG_CHECK(config.has("data"), config.name(), "data", "a training config needs a data: section");
}

at::Generator cpu_generator() { return at::detail::getDefaultCPUGenerator(); }

std::string format_duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  const auto s = static_cast<int64_t>(seconds + 0.5);
  char buf[32];
  if (s >= 3600) std::snprintf(buf, sizeof(buf), "%lldh%02lldm", static_cast<long long>(s / 3600), static_cast<long long>(s / 60 % 60));
  else if (s >= 60) std::snprintf(buf, sizeof(buf), "%lldm%02llds", static_cast<long long>(s / 60), static_cast<long long>(s % 60));
  else std::snprintf(buf, sizeof(buf), "%llds", static_cast<long long>(s));
  return buf;
}

}  // namespace

void DistributedOptions::check() const {
  TRIG_CHECK(bucket_mb >= 1, "", "bucket_mb", "must be >= 1");
  TRIG_CHECK(timeout_s > 0, "", "timeout_s", "must be > 0");
  TRIG_CHECK(liveness_s >= 0.5, "", "liveness_s", "must be >= 0.5 (the heartbeat beats every 0.25 s), got ", liveness_s);
}

void TrainOptions::check() const {
  TRIG_CHECK(steps >= 1, "", "steps", "must be >= 1");
  TRIG_CHECK(seed >= 0, "", "seed", "must be >= 0");
  TRIG_CHECK(batch_size >= 1, "", "batch_size", "must be >= 1");
  TRIG_CHECK(accumulation >= 1, "", "accumulation", "must be >= 1");
  TRIG_CHECK(log_every >= 1, "", "log_every", "must be >= 1");
  TRIG_CHECK(val_every >= 0 && val_clips >= 0, "", "val_every", "val_every and val_clips must be >= 0");
  TRIG_CHECK(checkpoint_every >= 1, "", "checkpoint_every", "must be >= 1");
  TRIG_CHECK(keep_checkpoints >= 1, "", "keep_checkpoints", "must be >= 1");
  TRIG_CHECK(max_nonfinite_steps >= 1, "", "max_nonfinite_steps", "must be >= 1");
  check_choice(init_from, {"native", "vggt", "dinov2", "omnivggt"}, "init_from");
  ema.check();
  TRIG_CHECK(distill.camera >= 0 && distill.depth >= 0 && distill.points >= 0, "", "distill",
             "the weights camera / depth / points must be >= 0");
  TRIG_CHECK(prior_drift.probability >= 0 && prior_drift.probability <= 1, "", "prior_drift.probability",
             "must be in [0, 1], got ", prior_drift.probability);
  TRIG_CHECK(prior_drift.scale_pct >= 0 && prior_drift.scale_pct < 100 && prior_drift.heading_deg_per_100m >= 0, "",
             "prior_drift", "scale_pct must be in [0, 100) and heading_deg_per_100m >= 0, got ", prior_drift.scale_pct, " and ",
             prior_drift.heading_deg_per_100m);
}

namespace {

// train.prior_drift: each clip's trajectory prior drifted with the options' probability, by a drift
// drawn uniformly below the stated bounds (signs from a drawn seed); the targets stay exact.
model::PriorInputs drift_priors(const model::PriorInputs& prior, const data::Batch& batch, int64_t frames,
                                const PriorDriftOptions& options) {
  model::PriorInputs out = prior;
  const int64_t b = prior.cam_from_ref.size(0), s = prior.cam_from_ref.size(1), c = s / frames;
  std::vector<at::Tensor> clips;
  for (int64_t i = 0; i < b; ++i) {
    const auto u = at::rand({3}, at::kDouble);
    const auto cfr = prior.cam_from_ref[i].to(at::kCPU, at::kDouble).reshape({frames, c, 4, 4});
    if (u[0].item<double>() >= options.probability) {
      clips.push_back(cfr);
      continue;
    }
    geometry::OdometryDrift drift;
    drift.scale_pct = options.scale_pct * u[1].item<double>();
    drift.heading_deg_per_100m = options.heading_deg_per_100m * u[2].item<double>();
    drift.seed = static_cast<uint64_t>(at::randint(0, int64_t{1} << 62, {1}, at::kLong).item<int64_t>());
    clips.push_back(geometry::drift_cam_from_ref(cfr, batch.ego_from_cam[i][0], drift));
  }
  out.cam_from_ref = at::stack(clips).reshape({b, s, 4, 4}).to(prior.cam_from_ref.options());
  return out;
}

}  // namespace

void Trainer::request_stop() { g_stop_requested.store(true); }

void Trainer::install_signal_handlers() {
  std::signal(SIGINT, on_stop_signal);
  std::signal(SIGTERM, on_stop_signal);
}

Trainer::Trainer(const Config& config, RunOptions run) : config_(config), run_(std::move(run)) {
  check_sections(config_);
  options_ = read_options<TrainOptions>(config_, "train");
  model_options_ = read_options<model::ModelOptions>(config_, "model");
  data_options_ = read_options<data::DataOptions>(config_, "data");
  if (config_.has("val_data")) val_options_ = read_options<data::DataOptions>(config_, "val_data");
  comm_ = run_.communicator;
  if (comm_) {
    state_.world_size = comm_->world_size();
    is_root_ = comm_->rank() == 0;
  }
  TRIG_CHECK(!options_.distributed.zero1 || distributed(), config_.origin("train.distributed.zero1"), "train.distributed.zero1",
             "ZeRO-1 shards the optimizer across ranks and needs a multi-process run (WORLD_SIZE > 1)");
  state_.zero1 = options_.distributed.zero1;

  // Seeding before construction makes the initial weights a function of train.seed alone.
  at::manual_seed(options_.seed);
  model_ = model::TrigModel(model_options_);
  if (!options_.init.empty()) {
    const auto weights = model::read_weights(options_.init);
    if (options_.init_from == "native") {
      model::load_state_dict(*model_, weights, options_.init);
    } else {
      const auto report = model::import_checkpoint(*model_, weights, model::parse_checkpoint_kind(options_.init_from), options_.init);
      spdlog::info("init: {} tensors from {} ({} kept at their initial values)", report.loaded, options_.init, report.initialised.size());
    }
  }
  model_->to(run_.device);
  TRIG_CHECK(!options_.prior_drift.enabled() || (model_options_.prior.scale == "rig" && model_options_.prior.type != "none"),
             config_.origin("train.prior_drift"), "train.prior_drift",
             "needs a prior with model.prior.scale: rig (a drifted trajectory would move the clip scale the targets use)");
  if (options_.distill.enabled()) {
    TRIG_CHECK(model_options_.prior.dropout == 0, config_.origin("train.distill"), "train.distill",
               "needs model.prior.dropout: 0 (a dropped prior changes the student's units, not the teacher's)");
    auto teacher_options = model_options_;
    teacher_options.causal.enabled = false;
    teacher_options.prior.traj_dropout = 0;
    teacher_ = model::TrigModel(teacher_options);
    model::load_state_dict(*teacher_, model::read_weights(options_.distill.teacher), options_.distill.teacher);
    teacher_->to(run_.device);
    teacher_->eval();
    for (auto& p : teacher_->parameters()) p.set_requires_grad(false);
    spdlog::info("distillation from {} (camera x{}, depth x{}, points x{})", options_.distill.teacher, options_.distill.camera,
                 options_.distill.depth, options_.distill.points);
  }
  for (const auto& item : model_->named_parameters(true))
    if (item.value().requires_grad()) parameters_.push_back({item.key(), item.value()});
  if (options_.distributed.zero1) {
    setup_zero1();
  } else {
    optimizer_ = std::make_unique<AdamW>(parameters_, options_.optim);
  }
  schedule_ = std::make_unique<LearningRateSchedule>(options_.optim, options_.steps);
  state_.total_steps = options_.steps;
  if (distributed()) {
    broadcast_model();  // rank 0's initial weights everywhere
    // Per-rank random streams (prior dropout) after the identical initialisation.
    at::manual_seed(static_cast<uint64_t>(data::mix_seed(static_cast<uint64_t>(options_.seed), static_cast<uint64_t>(comm_->rank()), 7)));
  }

  // After the broadcast: every rank averages the same weights (ZeRO-1 gathers them after each step).
  if (options_.ema.enabled()) ema_ = std::make_unique<WeightEma>(parameters_, options_.ema);

  if (!run_.resume.empty()) {
    std::optional<fs::path> folder;
    if (run_.resume == "auto") {
      folder = latest_checkpoint(run_.output / "checkpoints");
      if (!folder) spdlog::info("resume auto: no checkpoint in {}, starting fresh", (run_.output / "checkpoints").string());
    } else {
      folder = fs::path(run_.resume);
    }
    if (folder) resume_from(*folder);
  }
}

Trainer::~Trainer() = default;

void Trainer::resume_from(const fs::path& folder) {
  auto c = read_checkpoint(folder);
  const auto f = (folder / "trainer_state.json").string();
  TRIG_CHECK(c.state.total_steps == options_.steps, f, "total_steps", "the checkpoint's schedule has ", c.state.total_steps,
             " steps but train.steps is ", options_.steps, " (the OneCycle schedule would not continue)");
  TRIG_CHECK(c.state.world_size == state_.world_size && c.state.zero1 == options_.distributed.zero1, f, "world_size",
             "the checkpoint was written by ", c.state.world_size, " rank(s)", c.state.zero1 ? " with ZeRO-1" : "", "; this run has ",
             state_.world_size, c.state.zero1 != options_.distributed.zero1 ? " and a different train.distributed.zero1" : "",
             " (resume with the same world size and ZeRO setting)");
  // With an average, model.safetensors holds it and train_weights.safetensors the weights being trained.
  const bool has_train_weights = !c.train_weights.empty();
  model::load_state_dict(*model_, has_train_weights ? c.train_weights : c.model,
                         (folder / (has_train_weights ? "train_weights.safetensors" : "model.safetensors")).string());
  if (ema_) {
    if (has_train_weights) {
      ema_->load_averages(c.model, (folder / "model.safetensors").string());
    } else {
      ema_ = std::make_unique<WeightEma>(parameters_, options_.ema);
      spdlog::warn("resume: {} has no weight average (written without train.ema); it starts from the resumed weights", folder.string());
    }
  } else if (has_train_weights) {
    spdlog::warn("resume: {} holds a weight average (train.ema) that this run (without it) leaves behind", folder.string());
  }
  const int64_t rank = comm_ ? comm_->rank() : 0;
  if (options_.distributed.zero1) {
    TRIG_CHECK(static_cast<int64_t>(c.optimizer.size()) == state_.world_size, folder.string(), "optimizer", c.optimizer.size(),
               " optimizer shards for ", state_.world_size, " ranks");
    optimizer_->load_flat_state_dict(c.optimizer[static_cast<size_t>(rank)], folder.string() + " (optimizer shard of rank " +
                                                                                  std::to_string(rank) + ")");
  } else {
    TRIG_CHECK(c.optimizer.size() == 1, folder.string(), "optimizer", "expected one optimizer state file");
    optimizer_->load_state_dict(c.optimizer[0], (folder / "optimizer.safetensors").string());
  }
  // One generator state per rank (a [world_size, n] tensor when several ranks wrote it).
  cpu_generator().set_state(c.rng.dim() == 2 ? c.rng[rank].clone() : c.rng);
  state_ = c.state;
  spdlog::info("resumed from {} at step {} (sample {})", folder.string(), state_.step, state_.samples);
}

std::vector<std::string> Trainer::loss_term_names() const {
  std::vector<std::string> names{"loss"};
  if (model_options_.dpt.depth) names.insert(names.end(), {"depth_conf", "depth_reg", "depth_grad"});
  if (model_options_.dpt.points) names.insert(names.end(), {"point_conf", "point_reg", "point_grad"});
  if (model_options_.camera_head.enabled) {
    if (options_.loss.pose == "decoupled") {
      names.insert(names.end(), {"pose_traj", "pose_rig", "pose_fov", "traj_translation", "traj_rotation_deg", "rig_translation",
                                 "rig_rotation_deg"});
    } else {
      names.insert(names.end(), {"pose_T", "pose_R", "pose_FL"});
    }
  }
  if (options_.distill.enabled()) names.insert(names.end(), {"distill_camera", "distill_depth", "distill_points"});
  return names;
}

at::Tensor Trainer::forward_loss(const data::Batch& batch, std::map<std::string, double>& sums, int64_t micro_batches,
                                 model::ModelOutputs* outputs) {
  const auto t0 = Clock::now();
  const auto targets = make_targets(batch, options_.loss, run_.device, model_options_.prior.scale);
  const bool drift = options_.prior_drift.enabled() && model_->is_training();
  const auto prior = drift ? drift_priors(targets.prior, batch, targets.frames, options_.prior_drift) : targets.prior;
  model::ModelOutputs out;
  {
    const compat::CudaAutocastGuard autocast(run_.device.is_cuda() && options_.bf16);
    out = model_->forward(targets.images, targets.frames, prior);
  }
  const auto t1 = Clock::now();
  auto terms = compute_losses(out, targets, options_.loss);
  if (!teacher_.is_empty() && model_->is_training()) {
    model::ModelOutputs teacher;
    {
      at::NoGradGuard no_grad;
      const compat::CudaAutocastGuard autocast(run_.device.is_cuda() && options_.bf16);
      teacher = teacher_->forward(targets.images, targets.frames, targets.prior);
    }
    const auto& d = options_.distill;
    auto& loss = terms.at("loss");
    const auto term = [&](const char* name, const at::Tensor& student, const at::Tensor& target, double weight) {
      if (!student.defined() || !target.defined()) return;
      const auto l1 = (student.to(at::kFloat) - target.to(at::kFloat)).abs().mean();
      terms[name] = l1.detach();
      loss = loss + weight * l1;
    };
    term("distill_camera", out.pose_enc, teacher.pose_enc, d.camera);
    term("distill_depth", out.depth, teacher.depth, d.depth);
    term("distill_points", out.world_points, teacher.world_points, d.points);
  }
  for (const auto& [name, value] : terms) sums[name] += value.item<double>() / static_cast<double>(micro_batches);
  if (outputs) {
    *outputs = out;
  } else {  // a training step (validation is timed as a whole)
    times_.forward += seconds_between(t0, t1);
    times_.loss += seconds_between(t1, Clock::now());
  }
  return terms.at("loss");
}

StepResult Trainer::train_step(const std::vector<data::Batch>& micro_batches) {
  TRIG_CHECK(!micro_batches.empty(), "", "train_step", "no micro-batch");
  StepResult r;
  const auto sv = schedule_->at(state_.step);
  r.lr = sv.lr;
  model_->train();
  for (auto& p : parameters_) p.param.mutable_grad().reset();
  const auto n = static_cast<int64_t>(micro_batches.size());
  for (const auto& batch : micro_batches) {
    const auto loss = forward_loss(batch, r.terms, n);
    if (!std::isfinite(loss.item<double>())) {
      r.skipped = true;
      break;
    }
    const auto t0 = Clock::now();
    (loss / static_cast<double>(n)).backward();
    times_.backward += seconds_between(t0, Clock::now());
  }
  const auto optimizer_start = Clock::now();
  if (distributed()) {
    // One small all-reduce agrees on the logged terms (mean over ranks), on skipping (any rank's
    // non-finite loss skips the step everywhere) and on stopping (a signal seen by any rank).
    const auto names = loss_term_names();
    auto packed = at::zeros({static_cast<int64_t>(names.size()) + 2}, at::kDouble);
    for (size_t i = 0; i < names.size(); ++i) {
      const auto it = r.terms.find(names[i]);
      packed[static_cast<int64_t>(i)] = it == r.terms.end() ? std::numeric_limits<double>::quiet_NaN() : it->second;
    }
    packed[static_cast<int64_t>(names.size())] = r.skipped ? 1.0 : 0.0;
    packed[static_cast<int64_t>(names.size()) + 1] = g_stop_requested.load() ? 1.0 : 0.0;
    comm_->all_reduce_sum(packed);
    const auto world = static_cast<double>(comm_->world_size());
    for (size_t i = 0; i < names.size(); ++i) r.terms[names[i]] = packed[static_cast<int64_t>(i)].item<double>() / world;
    r.skipped = packed[static_cast<int64_t>(names.size())].item<double>() > 0;
    stop_agreed_ = stop_agreed_ || packed[static_cast<int64_t>(names.size()) + 1].item<double>() > 0;
  }
  if (!r.skipped) {
    r.grad_norm = distributed() ? synchronise_and_clip_gradients() : clip_grad_norm(parameters_, options_.optim.clip_grad_norm);
    r.skipped = !std::isfinite(r.grad_norm);
  }
  if (r.skipped) {
    ++state_.skipped_steps;
    ++state_.nonfinite_in_a_row;
    spdlog::warn("step {}: non-finite {} (loss {}), step skipped ({} in a row, {} in all)", state_.step,
                 std::isfinite(r.terms["loss"]) ? "gradient" : "loss", r.terms["loss"], state_.nonfinite_in_a_row, state_.skipped_steps);
    for (auto& p : parameters_) p.param.mutable_grad().reset();
    TRIG_CHECK(state_.nonfinite_in_a_row < options_.max_nonfinite_steps, run_.output.string(), "train.max_nonfinite_steps",
               state_.nonfinite_in_a_row, " steps in a row had a non-finite loss or gradient; stopping (the last checkpoint is intact)");
  } else {
    optimizer_->step(sv.lr, sv.beta1);
    if (options_.distributed.zero1) all_gather_parameters();
    // The updates before this one: the steps taken so far (skipped steps do not update).
    if (ema_) ema_->update(state_.step - state_.skipped_steps);
    state_.nonfinite_in_a_row = 0;
  }
  times_.optimizer += seconds_between(optimizer_start, Clock::now());
  ++times_.steps;
  ++state_.step;
  return r;
}

bool Trainer::distributed() const { return comm_ && comm_->world_size() > 1; }

void Trainer::broadcast_model() {
  std::vector<at::Tensor> tensors;
  for (const auto& p : model_->parameters(true)) tensors.push_back(p.detach());
  for (const auto& b : model_->buffers(true)) tensors.push_back(b);
  at::NoGradGuard no_grad;
  comm_->broadcast(tensors, 0, options_.distributed.bucket_mb << 20);
}

void Trainer::setup_zero1() {
  const int64_t world = comm_->world_size(), rank = comm_->rank();
  offsets_.clear();
  flat_length_ = 0;
  for (const auto& p : parameters_) {
    offsets_.push_back(flat_length_);
    flat_length_ += p.param.numel();
  }
  shard_length_ = (flat_length_ + world - 1) / world;
  const int64_t lo = rank * shard_length_, hi = std::min(flat_length_, lo + shard_length_);
  std::vector<AdamW::Slice> slices;
  for (size_t i = 0; i < parameters_.size(); ++i) {
    const int64_t a = std::max(lo, offsets_[i]), b = std::min(hi, offsets_[i] + parameters_[i].param.numel());
    if (a < b) {
      slices.push_back({parameters_[i], a - offsets_[i], b - a});
      slice_starts_.push_back(a);
    }
  }
  optimizer_ = std::make_unique<AdamW>(std::move(slices), options_.optim);
  spdlog::info("ZeRO-1: {} parameters in {} shards of {} elements; rank {} updates {} slices", flat_length_, world, shard_length_, rank,
               optimizer_->slices().size());
}

double Trainer::synchronise_and_clip_gradients() {
  at::NoGradGuard no_grad;
  // Every rank needs the same bucket layout: a parameter without a gradient gets zeros.
  std::vector<at::Tensor> grads;
  for (auto& p : parameters_) {
    auto& g = p.param.mutable_grad();
    if (!g.defined()) g = at::zeros_like(p.param);
    else if (!g.is_contiguous()) g = g.contiguous();
    grads.push_back(g);
  }
  const double max_norm = options_.optim.clip_grad_norm;
  if (!options_.distributed.zero1) {
    comm_->all_reduce_mean(grads, options_.distributed.bucket_mb << 20);
    return clip_grad_norm(parameters_, max_norm);
  }
  // ZeRO-1: reduce-scatter the flat gradient; this rank keeps the mean of its shard only.
  auto flat = at::zeros({shard_length_ * comm_->world_size()}, grads.front().options());
  for (size_t i = 0; i < grads.size(); ++i) flat.narrow(0, offsets_[i], grads[i].numel()).copy_(grads[i].view({-1}));
  const auto shard = comm_->reduce_scatter_mean(flat, options_.distributed.bucket_mb << 20);
  const int64_t lo = comm_->rank() * shard_length_;
  const auto& slices = optimizer_->slices();
  for (size_t k = 0; k < slices.size(); ++k) {
    const auto& s = slices[k];
    s.parameter.param.grad().view({-1}).narrow(0, s.offset, s.length).copy_(shard.narrow(0, slice_starts_[k] - lo, s.length));
  }
  auto sq = shard.to(at::kDouble).pow(2).sum();
  comm_->all_reduce_sum(sq);
  const double norm = std::sqrt(sq.item<double>());
  if (std::isfinite(norm) && max_norm > 0) {
    const double coef = std::min(1.0, max_norm / (norm + 1e-6));
    for (const auto& s : optimizer_->slices()) s.parameter.param.grad().view({-1}).narrow(0, s.offset, s.length).mul_(coef);
  }
  return norm;
}

void Trainer::all_gather_parameters() {
  at::NoGradGuard no_grad;
  const int64_t lo = comm_->rank() * shard_length_;
  auto shard = at::zeros({shard_length_}, parameters_.front().param.options().requires_grad(false));
  for (size_t i = 0; i < parameters_.size(); ++i) {
    const auto& p = parameters_[i].param;
    const int64_t a = std::max(lo, offsets_[i]), b = std::min(lo + shard_length_, offsets_[i] + p.numel());
    if (a < b) shard.narrow(0, a - lo, b - a).copy_(p.detach().view({-1}).narrow(0, a - offsets_[i], b - a));
  }
  const auto full = comm_->all_gather(shard);
  for (size_t i = 0; i < parameters_.size(); ++i) {
    auto& p = parameters_[i].param;
    p.detach().view({-1}).copy_(full.narrow(0, offsets_[i], p.numel()));
  }
}

std::map<std::string, double> Trainer::validate() {
  std::map<std::string, double> sums;
  if (!val_options_) return sums;
  model_->eval();
  at::NoGradGuard no_grad;
  // Validate the average, as the checkpoint holds it; swapped back however validation ends.
  struct AverageIn {
    WeightEma* ema;
    explicit AverageIn(WeightEma* e) : ema(e) { if (ema) ema->swap(); }
    ~AverageIn() { if (ema) ema->swap(); }
  } average_in(ema_.get());
  auto loader = data::make_evaluation_loader(*val_options_);
  int64_t count = 0;
  std::vector<std::map<std::string, double>> per_clip;
  std::vector<double> pair_errors, all_pair_errors;  // camera 0 (the protocol's ego poses), every camera
  while (options_.val_clips == 0 || count < options_.val_clips) {
    auto clip = loader->next();
    if (!clip) break;
    std::map<std::string, double> terms;
    model::ModelOutputs out;
    const auto batch = data::collate({*clip});
    forward_loss(batch, terms, 1, &out);
    // The paper's depth and pose metrics on the metric outputs (no alignment), per clip: Abs Rel and
    // δ<1.25 on camera depth with ground truth; AUC@30 over the frame pairs of camera 0's stream — the
    // ego poses trig_eval scores (protocol.cpp: ego_from_cam[0]·cam_from_ref[t][0]; a fixed left factor
    // leaves relative-pose errors unchanged) — as val_auc30, and pooled over all C streams as
    // val_auc30_all_cameras (C times the pairs: steadier on few clips, but not the protocol's number).
    const int64_t s = clip->frames() * clip->cameras(), h = clip->images.size(3), w = clip->images.size(4);
    if (out.depth.defined()) {
      const auto gt = batch.depth.reshape({s, h, w}).to(at::kFloat);
      const auto pred = out.metric_depth().reshape({s, h, w}).to(at::kCPU, at::kFloat);
      const auto d = eval::depth_metrics(pred, gt, at::isfinite(gt) & (gt > 0));
      terms["abs_rel"] = d.abs_rel;
      terms["delta_1.25"] = d.delta;
    }
    if (out.pose_enc.defined()) {
      const auto pred = geometry::extrinsics_from_pose_encoding(out.metric_pose_enc()[0].to(at::kCPU, at::kDouble), h, w).cam_from_ref;
      const auto gt = batch.cam_from_ref.reshape({s, 4, 4}).to(at::kDouble);
      for (int64_t c = 0; c < clip->cameras(); ++c) {
        std::vector<int64_t> stream;
        for (int64_t f = 0; f < clip->frames(); ++f) stream.push_back(f * clip->cameras() + c);
        const auto errors = eval::relative_pose_errors(pred, gt, stream).max_deg();
        all_pair_errors.insert(all_pair_errors.end(), errors.begin(), errors.end());
        if (c == 0) pair_errors.insert(pair_errors.end(), errors.begin(), errors.end());
      }
    }
    per_clip.push_back(std::move(terms));
    ++count;
  }
  for (const auto& terms : per_clip)
    for (const auto& [k, v] : terms) sums["val_" + k] += v / static_cast<double>(per_clip.size());
  if (!pair_errors.empty()) {
    sums["val_auc30"] = eval::pose_auc(pair_errors, 30);
    sums["val_pose_pairs"] = static_cast<double>(pair_errors.size());
    std::nth_element(pair_errors.begin(), pair_errors.begin() + pair_errors.size() / 2, pair_errors.end());
    sums["val_pose_median_deg"] = pair_errors[pair_errors.size() / 2];
    sums["val_auc30_all_cameras"] = eval::pose_auc(all_pair_errors, 30);
    sums["val_pose_pairs_all_cameras"] = static_cast<double>(all_pair_errors.size());
  }
  model_->train();
  return sums;
}

fs::path Trainer::save_checkpoint() {
  CheckpointContents c;
  c.state = state_;
  c.model = model::state_dict(*model_);
  for (auto& [k, v] : c.model) v = v.to(at::kCPU);
  if (ema_) {
    // model.safetensors: the average (what the tools load); train_weights.safetensors: for resuming.
    // Copies: on the CPU the state dict's tensors are the parameters themselves, which swap() overwrites.
    c.train_weights = std::move(c.model);
    for (auto& [k, v] : c.train_weights) v = v.clone();
    ema_->swap();
    c.model = model::state_dict(*model_);
    for (auto& [k, v] : c.model) v = v.to(at::kCPU).clone();
    ema_->swap();
  }
  c.rng = cpu_generator().get_state();
  if (options_.distributed.zero1) {
    // Gather every rank's shard state (equal sizes) so that rank 0 can write them all.
    const auto mine = optimizer_->flat_state_dict(shard_length_);
    const auto exp_avg = comm_->all_gather(*io::find_tensor(mine, "exp_avg")).chunk(comm_->world_size());
    const auto exp_avg_sq = comm_->all_gather(*io::find_tensor(mine, "exp_avg_sq")).chunk(comm_->world_size());
    const auto steps = comm_->all_gather(io::find_tensor(mine, "step")->reshape({1}));
    for (int64_t r = 0; r < comm_->world_size(); ++r)
      c.optimizer.push_back({{"exp_avg", exp_avg[r].cpu()}, {"exp_avg_sq", exp_avg_sq[r].cpu()}, {"step", steps[r].cpu().reshape({})}});
  } else {
    auto opt = optimizer_->state_dict();
    for (auto& [k, v] : opt) v = v.to(at::kCPU);
    c.optimizer.push_back(std::move(opt));
  }
  if (distributed()) c.rng = comm_->all_gather(c.rng.unsqueeze(0));  // [world_size, n]: one stream per rank
  c.config_yaml = config_.to_yaml();
  const auto dir = run_.output / "checkpoints";
  fs::path folder = dir / checkpoint_name(state_.step);
  if (is_root_) {
    folder = write_checkpoint(dir, c);
    prune_checkpoints(dir, options_.keep_checkpoints);
  }
  if (distributed()) comm_->barrier();  // nobody runs ahead of a checkpoint that is still being written
  return folder;
}

RunResult Trainer::run() {
  RunResult result;
  fs::create_directories(run_.output);
  config_.save((run_.output / "config.yaml").string());
  const int64_t world = state_.world_size;
  TRIG_CHECK(options_.batch_size % world == 0, config_.origin("train.batch_size"), "train.batch_size", "the global batch size ",
             options_.batch_size, " is not divisible by the ", world, " ranks");
  const int64_t per_rank = options_.batch_size / world;
  const int64_t per_step = options_.batch_size * options_.accumulation;
  const int64_t rank = comm_ ? comm_->rank() : 0;
  // Rig-scaled targets need a rig baseline: a clip without one is an error (skipped with
  // data.loader.skip_bad_samples) before it reaches a step.
  auto loader = data::make_training_loader(data_options_, state_.samples / world, rank, world,
                                           model_options_.prior.scale == "rig", per_step, options_.steps);
  for (const auto& stage : data_options_.progressive) {
    spdlog::info("progressive resizing: steps before {} train at {}x{}", static_cast<int64_t>(std::ceil(stage.until * options_.steps)),
                 stage.width, stage.height);
  }

  std::vector<std::string> columns = loss_term_names();
  columns.insert(columns.end(), {"lr", "grad_norm", "skipped", "step_seconds", "clips_per_second"});
  if (val_options_ && options_.val_every > 0) {
    for (const auto& n : loss_term_names()) columns.push_back("val_" + n);
    if (model_options_.dpt.depth) columns.insert(columns.end(), {"val_abs_rel", "val_delta_1.25"});
    if (model_options_.camera_head.enabled) columns.insert(columns.end(), {"val_auc30", "val_pose_pairs", "val_pose_median_deg", "val_auc30_all_cameras", "val_pose_pairs_all_cameras"});
  }
  std::unique_ptr<CsvLog> csv;
  std::unique_ptr<TensorBoardWriter> tb;
  if (is_root_) {
    const auto resume_step = state_.step > 0 ? std::optional<int64_t>(state_.step) : std::nullopt;
    csv = std::make_unique<CsvLog>(run_.output, columns, resume_step);
    tb = std::make_unique<TensorBoardWriter>(run_.output, resume_step);
  }
  spdlog::info("training {} for {} steps ({} clips of {}x{} views per step{}), {} trainable tensors ({} with weight decay), output {}",
               model_options_.name, options_.steps, per_step, data_options_.clip.frames,
               data_options_.clip.cameras.empty() ? std::string("all") : std::to_string(data_options_.clip.cameras.size()),
               options_.accumulation > 1 ? ", " + std::to_string(options_.accumulation) + " accumulated" : "", parameters_.size(),
               std::count_if(parameters_.begin(), parameters_.end(), decays), run_.output.string());

  const auto start = std::chrono::steady_clock::now();
  const int64_t first_step = state_.step;
  const double elapsed_before = state_.elapsed_seconds;
  bool saved_at_current = false;
  const bool tty = ::isatty(STDERR_FILENO) != 0;
  while (state_.step < options_.steps) {
    const bool stop = distributed() ? stop_agreed_ : g_stop_requested.load();
    if (stop || (run_.stop_after >= 0 && state_.step >= run_.stop_after)) {
      result.interrupted = true;
      break;
    }
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<data::Batch> micro;
    for (int64_t a = 0; a < options_.accumulation; ++a) {
      std::vector<data::Clip> clips;
      for (int64_t i = 0; i < per_rank; ++i) {
        auto clip = loader->next();
        TRIG_CHECK(clip.has_value(), "", "data", "the training stream ended");
        clips.push_back(std::move(*clip));
      }
      micro.push_back(data::collate(clips));
    }
    times_.data += seconds_between(t0, Clock::now());
    const int64_t step = state_.step;
    const auto r = train_step(micro);
    state_.samples = loader->position() * world;
    saved_at_current = false;
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    result.losses.push_back(r.skipped ? std::numeric_limits<double>::quiet_NaN() : r.terms.at("loss"));

    std::map<std::string, double> row = r.terms;
    row["lr"] = r.lr;
    row["grad_norm"] = r.grad_norm;
    row["skipped"] = r.skipped ? 1.0 : 0.0;
    row["step_seconds"] = dt;
    row["clips_per_second"] = static_cast<double>(per_step) / dt;
    const auto bookkeeping_start = Clock::now();
    if (val_options_ && options_.val_every > 0 && state_.step % options_.val_every == 0) {
      const auto val_start = Clock::now();
      const auto val = validate();
      times_.validation += seconds_between(val_start, Clock::now());
      row.insert(val.begin(), val.end());
      auto metric = [&](const char* k) { return val.count(k) ? val.at(k) : std::numeric_limits<double>::quiet_NaN(); };
      if (val.count("val_loss"))
        spdlog::info("step {}: validation loss {:.5f}, Abs Rel {:.3f}, δ<1.25 {:.1f} %, AUC@30 {:.1f}", state_.step, val.at("val_loss"),
                     metric("val_abs_rel"), 100 * metric("val_delta_1.25"), metric("val_auc30"));
    }
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    state_.elapsed_seconds = elapsed_before + elapsed;
    if (is_root_) {
      csv->append(step, row);
      tb->add_scalars(step, row);
      const double rate = static_cast<double>(state_.step - first_step) / elapsed;
      const double eta = static_cast<double>(options_.steps - state_.step) / rate;
      if (run_.progress && tty) {
        const int width = 24;
        const int filled = static_cast<int>(width * state_.step / options_.steps);
        std::fprintf(stderr, "\rstep %lld/%lld [%s%s] loss %.4f  lr %.2e  %.2f it/s  ETA %s   ", static_cast<long long>(state_.step),
                     static_cast<long long>(options_.steps), std::string(filled, '#').c_str(), std::string(width - filled, '.').c_str(),
                     row.at("loss"), r.lr, rate, format_duration(eta).c_str());
        std::fflush(stderr);
      }
      if (state_.step % options_.log_every == 0 || state_.step == options_.steps) {
        if (run_.progress && tty) std::fprintf(stderr, "\n");
        spdlog::info("step {}/{}: loss {:.5f}  lr {:.3e}  grad {:.3f}  {:.2f} s/step  ETA {}{}", state_.step, options_.steps, row.at("loss"),
                     r.lr, r.grad_norm, dt, format_duration(eta), r.skipped ? "  (skipped)" : "");
      }
    }
    if (state_.step % options_.checkpoint_every == 0) {
      result.last_checkpoint = save_checkpoint();
      saved_at_current = true;
      if (tb) tb->flush();
    }
    times_.bookkeeping += seconds_between(bookkeeping_start, Clock::now());
  }
  times_.bookkeeping -= times_.validation;  // validation ran inside the bookkeeping interval
  if (run_.progress && tty && is_root_) std::fprintf(stderr, "\n");
  if (!saved_at_current && state_.step > first_step) result.last_checkpoint = save_checkpoint();
  if (result.interrupted) {
    spdlog::info("stopped at step {}; checkpoint {} (continue with --resume auto)", state_.step, result.last_checkpoint.string());
  }
  if (is_root_) {
    tb->flush();
    if (options_.plot && state_.step > 0) {
      std::vector<std::string> curves{"loss"};
      if (val_options_ && options_.val_every > 0) curves.push_back("val_loss");
      plot_loss_curve(run_.output / "metrics.csv", run_.output / "loss_curve.png", curves, std::max<int64_t>(5, options_.steps / 15));
    }
  }
  if (distributed() && state_.step > first_step) {
    const double mb = static_cast<double>(comm_->bytes_communicated()) / (1 << 20);
    spdlog::info("rank {} put {:.2f} MiB into collectives in {} steps ({:.2f} MiB per step{})", comm_->rank(), mb, state_.step - first_step,
                 mb / static_cast<double>(state_.step - first_step), options_.distributed.zero1 ? ", ZeRO-1" : "");
  }
  if (is_root_ && times_.steps > 0) {
    const auto& t = times_;
    const double n = static_cast<double>(t.steps);
    const double total = t.data + t.forward + t.loss + t.backward + t.optimizer + t.validation + t.bookkeeping;
    spdlog::info("time per step ({} steps, {:.3f} s): data {:.3f}, forward {:.3f}, loss {:.3f}, backward {:.3f}, clip + optimizer {:.3f}, "
                 "validation {:.3f}, logging + checkpoints {:.3f} s",
                 t.steps, total / n, t.data / n, t.forward / n, t.loss / n, t.backward / n, t.optimizer / n, t.validation / n,
                 t.bookkeeping / n);
  }
  result.steps_done = state_.step;
  result.skipped_steps = state_.skipped_steps;
  result.times = times_;
  return result;
}

}  // namespace trig::train
