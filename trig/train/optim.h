#pragma once
// Optimisation (paper, appendix "Training Details"; DESIGN §7): AdamW (lr 1e-4, weight decay 0.05,
// betas (0.9, 0.95)) with no decay on biases, norms and other 1-D parameters; OneCycle with cosine
// annealing, 10 % warm-up and both division factors 100, per-step values identical to PyTorch's
// torch.optim.lr_scheduler.OneCycleLR; gradient clipping at 1.0 as torch.nn.utils.clip_grad_norm_.
//
// AdamW is written here (not torch::optim::AdamW) so that its state has stable, named tensors for
// the checkpoint and so that ZeRO-1 can update a shard of each parameter (a flat slice); its update
// is PyTorch's AdamW step, operation for operation (tested against torch::optim::AdamW).

#include <ATen/ATen.h>

#include <cstdint>
#include <string>
#include <vector>

#include "trig/io/safetensors.h"  // NamedTensors

namespace trig::train {

// The `optim:` section of a training config.
struct OptimOptions {
  double lr = 1e-4;            // OneCycle's max_lr
  double weight_decay = 0.05;
  double beta1 = 0.9, beta2 = 0.95;
  double eps = 1e-8;
  std::string schedule = "one_cycle";  // one_cycle | constant
  double pct_start = 0.1;              // warm-up fraction
  double div_factor = 100.0;           // initial_lr = lr / div_factor
  double final_div_factor = 100.0;     // min_lr = initial_lr / final_div_factor
  std::string anneal = "cos";          // cos | linear
  bool three_phase = false;
  // OneCycleLR's cycle_momentum (beta1 between base and max momentum). PyTorch's default is on; the
  // paper states betas (0.9, 0.95), which only hold with it off, so off is the default here.
  bool cycle_momentum = false;
  double base_momentum = 0.85, max_momentum = 0.95;
  double clip_grad_norm = 1.0;  // <= 0: no clipping (the norm is still measured)
  template <class V>
  void visit(V&& v) {
    v("lr", lr);
    v("weight_decay", weight_decay);
    v("beta1", beta1);
    v("beta2", beta2);
    v("eps", eps);
    v("schedule", schedule);
    v("pct_start", pct_start);
    v("div_factor", div_factor);
    v("final_div_factor", final_div_factor);
    v("anneal", anneal);
    v("three_phase", three_phase);
    v("cycle_momentum", cycle_momentum);
    v("base_momentum", base_momentum);
    v("max_momentum", max_momentum);
    v("clip_grad_norm", clip_grad_norm);
  }
  void check() const;
};

struct ScheduleValue {
  double lr = 0;
  double beta1 = 0;
};

// OneCycleLR as PyTorch computes it: value at optimizer step `step` (0-based; PyTorch's
// scheduler.last_epoch after `step` calls of scheduler.step()). Valid for 0 <= step <= total_steps.
class LearningRateSchedule {
 public:
  LearningRateSchedule(const OptimOptions& options, int64_t total_steps);
  ScheduleValue at(int64_t step) const;
  int64_t total_steps() const { return total_steps_; }

 private:
  struct Phase {
    double end_step;
    double start_lr, end_lr, start_momentum, end_momentum;
  };
  OptimOptions options_;
  int64_t total_steps_;
  std::vector<Phase> phases_;
};

struct NamedParameter {
  std::string name;
  at::Tensor param;  // a leaf with requires_grad
};

// True for parameters that get weight decay: tensors with >= 2 dimensions (weights of linear and
// conv layers, tokens, embeddings); biases, norm weights and LayerScale gammas (1-D) get none.
bool decays(const NamedParameter& p);

class AdamW {
 public:
  // Each entry updates elements [offset, offset + length) of the flattened parameter; length -1 =
  // the whole parameter. The default (one entry per parameter) is ordinary AdamW; ZeRO-1 passes
  // each rank's slices.
  struct Slice {
    NamedParameter parameter;
    int64_t offset = 0;
    int64_t length = -1;
  };
  AdamW(const std::vector<NamedParameter>& parameters, const OptimOptions& options);
  AdamW(std::vector<Slice> slices, const OptimOptions& options);

  // One AdamW step with this learning rate and beta1 (the schedule's values). Slices whose
  // parameter has no gradient are skipped, as PyTorch skips params with grad None.
  void step(double lr, double beta1);

  // "<name>.exp_avg", "<name>.exp_avg_sq" (the slice's elements) and "<name>.step" (float64 scalar).
  io::NamedTensors state_dict() const;
  // Strict: every slice's tensors must be present with the right sizes; errors name `source`.
  void load_state_dict(const io::NamedTensors& tensors, const std::string& source);

  // ZeRO-1 shard state: the slices' exp_avg / exp_avg_sq concatenated in slice order and zero-padded
  // to `length` elements ("exp_avg", "exp_avg_sq"), plus "step" (every slice has taken the same number
  // of steps, as ZeRO-1 gives every parameter a gradient). Equal sizes on all ranks, so they can be
  // gathered.
  io::NamedTensors flat_state_dict(int64_t length) const;
  void load_flat_state_dict(const io::NamedTensors& tensors, const std::string& source);

  const std::vector<Slice>& slices() const { return slices_; }
  int64_t num_decay() const;     // parameters (slices) with weight decay
  int64_t num_no_decay() const;

 private:
  struct State {
    at::Tensor exp_avg, exp_avg_sq;
    double step = 0;
  };
  std::vector<Slice> slices_;
  std::vector<State> state_;
  OptimOptions options_;
};

// torch.nn.utils.clip_grad_norm_(params, max_norm) (L2): returns the total norm before clipping and
// scales the gradients by min(1, max_norm / (norm + 1e-6)) when max_norm > 0. Parameters without a
// gradient are ignored. A non-finite norm leaves the gradients untouched (the step is skipped).
double clip_grad_norm(const std::vector<NamedParameter>& parameters, double max_norm);

// `train.ema`: an exponential moving average of the weights (Polyak averaging), updated after every
// optimizer step that was taken: ema ← d·ema + (1 − d)·θ. With `warmup`, d = min(decay, (1 + n) /
// (10 + n)) after n earlier updates (TensorFlow's ExponentialMovingAverage num_updates, timm's
// ModelEmaV2 warm-up), so the average does not remember the random initialisation for 1/(1 − decay)
// steps. Validation and the checkpoint's model.safetensors (what trig_eval, trig_infer and trig_export
// load) use the average; the weights being trained are kept beside it for resuming (checkpoint.h).
struct EmaOptions {
  double decay = 0.0;  // 0 = off
  bool warmup = true;
  template <class V>
  void visit(V&& v) {
    v("decay", decay);
    v("warmup", warmup);
  }
  bool enabled() const { return decay > 0; }
  void check() const;
};

class WeightEma {
 public:
  // Starts as a copy of the parameters' current values.
  WeightEma(const std::vector<NamedParameter>& parameters, const EmaOptions& options);
  // The decay of the update that follows `updates` earlier ones.
  double decay_at(int64_t updates) const;
  // One update from the parameters' current values; `updates` = the updates before this one.
  void update(int64_t updates);
  // Exchanges the averages and the parameters' values in place (a second call undoes it): validation
  // and checkpoints run between two swaps.
  void swap();
  // The averages by parameter name.
  io::NamedTensors averages() const;
  // Strict: every parameter's average must be present with its shape; errors name `source`.
  void load_averages(const io::NamedTensors& tensors, const std::string& source);

 private:
  std::vector<NamedParameter> parameters_;
  std::vector<at::Tensor> averages_;
  EmaOptions options_;
};

}  // namespace trig::train
