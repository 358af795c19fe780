#include "trig/train/optim.h"

#include <ATen/core/grad_mode.h>

#include <algorithm>
#include <cmath>
#include <map>

#include "trig/core/config.h"
#include "trig/core/error.h"

namespace trig::train {

void OptimOptions::check() const {
  TRIG_CHECK(lr > 0 && std::isfinite(lr), "", "lr", "must be > 0");
  TRIG_CHECK(weight_decay >= 0, "", "weight_decay", "must be >= 0");
  TRIG_CHECK(beta1 >= 0 && beta1 < 1, "", "beta1", "must be in [0, 1)");
  TRIG_CHECK(beta2 >= 0 && beta2 < 1, "", "beta2", "must be in [0, 1)");
  TRIG_CHECK(eps > 0, "", "eps", "must be > 0");
  check_choice(schedule, {"one_cycle", "constant"}, "schedule");
  check_choice(anneal, {"cos", "linear"}, "anneal");
  TRIG_CHECK(pct_start >= 0 && pct_start <= 1, "", "pct_start", "must be in [0, 1] (as OneCycleLR)");
  TRIG_CHECK(div_factor > 0 && final_div_factor > 0, "", "div_factor", "div_factor and final_div_factor must be > 0");
  TRIG_CHECK(base_momentum >= 0 && base_momentum < 1 && max_momentum >= 0 && max_momentum < 1, "", "base_momentum",
             "base_momentum and max_momentum must be in [0, 1)");
}

LearningRateSchedule::LearningRateSchedule(const OptimOptions& options, int64_t total_steps)
    : options_(options), total_steps_(total_steps) {
  TRIG_CHECK(total_steps > 0, "", "train.steps", "OneCycle needs at least one step, got ", total_steps);
  const double initial = options.lr / options.div_factor;
  const double max = options.lr;
  const double min = initial / options.final_div_factor;
  const double total = static_cast<double>(total_steps);
  const double mmax = options.max_momentum, mbase = options.base_momentum;
  // The same expressions, in the same order, as OneCycleLR.__init__ (so the doubles are identical).
  if (options.three_phase) {
    phases_ = {{options.pct_start * total - 1, initial, max, mmax, mbase},
               {2 * options.pct_start * total - 2, max, initial, mbase, mmax},
               {total - 1, initial, min, mmax, mmax}};
  } else {
    phases_ = {{options.pct_start * total - 1, initial, max, mmax, mbase}, {total - 1, max, min, mbase, mmax}};
  }
  // OneCycleLR divides by each phase's length; a zero-length phase is a ZeroDivisionError there.
  double start = 0;
  for (const auto& p : phases_) {
    if (options.schedule != "one_cycle") break;
    TRIG_CHECK(p.end_step != start, "", "train.optim.pct_start", "pct_start ", options.pct_start, " with ", total_steps,
               " steps gives a OneCycle phase of zero length (PyTorch's OneCycleLR fails there too)");
    start = p.end_step;
  }
}

ScheduleValue LearningRateSchedule::at(int64_t step) const {
  TRIG_CHECK(step >= 0 && step <= total_steps_, "", "step", "schedule step ", step, " outside [0, ", total_steps_, "]");
  if (options_.schedule == "constant") return {options_.lr, options_.beta1};
  auto anneal = [&](double start, double end, double pct) {
    if (options_.anneal == "linear") return (end - start) * pct + start;
    const double cos_out = std::cos(M_PI * pct) + 1;
    return end + (start - end) / 2.0 * cos_out;
  };
  const double s = static_cast<double>(step);
  double start_step = 0;
  for (size_t i = 0; i < phases_.size(); ++i) {
    const auto& p = phases_[i];
    if (s <= p.end_step || i + 1 == phases_.size()) {
      const double pct = (s - start_step) / (p.end_step - start_step);
      ScheduleValue v;
      v.lr = anneal(p.start_lr, p.end_lr, pct);
      v.beta1 = options_.cycle_momentum ? anneal(p.start_momentum, p.end_momentum, pct) : options_.beta1;
      return v;
    }
    start_step = p.end_step;
  }
  return {};
}

bool decays(const NamedParameter& p) { return p.param.dim() >= 2; }

AdamW::AdamW(const std::vector<NamedParameter>& parameters, const OptimOptions& options)
    : AdamW(
          [&] {
            std::vector<Slice> slices;
            for (const auto& p : parameters) slices.push_back({p, 0, -1});
            return slices;
          }(),
          options) {}

AdamW::AdamW(std::vector<Slice> slices, const OptimOptions& options) : slices_(std::move(slices)), options_(options) {
  state_.resize(slices_.size());
  for (size_t i = 0; i < slices_.size(); ++i) {
    auto& s = slices_[i];
    TORCH_CHECK(s.parameter.param.is_contiguous(), "AdamW: parameter ", s.parameter.name, " is not contiguous");
    const int64_t n = s.parameter.param.numel();
    if (s.length < 0) s.length = n - s.offset;
    TORCH_CHECK(s.offset >= 0 && s.offset + s.length <= n, "AdamW: slice of ", s.parameter.name, " out of range");
    const auto opts = s.parameter.param.options().requires_grad(false);
    state_[i].exp_avg = at::zeros({s.length}, opts);
    state_[i].exp_avg_sq = at::zeros({s.length}, opts);
  }
}

void AdamW::step(double lr, double beta1) {
  at::NoGradGuard no_grad;
  const double beta2 = options_.beta2;
  for (size_t i = 0; i < slices_.size(); ++i) {
    const auto& s = slices_[i];
    const auto& full = s.parameter.param;
    if (!full.grad().defined()) continue;
    auto param = full.view({-1}).narrow(0, s.offset, s.length);
    const auto grad = full.grad().reshape({-1}).narrow(0, s.offset, s.length);
    auto& st = state_[i];
    st.step += 1;
    // PyTorch's _single_tensor_adamw (1.13), in this order.
    const double wd = decays(s.parameter) ? options_.weight_decay : 0.0;
    param.mul_(1 - lr * wd);
    st.exp_avg.mul_(beta1).add_(grad, 1 - beta1);
    st.exp_avg_sq.mul_(beta2).addcmul_(grad, grad, 1 - beta2);
    const double bias_correction1 = 1 - std::pow(beta1, st.step);
    const double bias_correction2 = 1 - std::pow(beta2, st.step);
    const double step_size = lr / bias_correction1;
    const auto denom = (st.exp_avg_sq.sqrt() / std::sqrt(bias_correction2)).add_(options_.eps);
    param.addcdiv_(st.exp_avg, denom, -step_size);
  }
}

io::NamedTensors AdamW::state_dict() const {
  io::NamedTensors out;
  for (size_t i = 0; i < slices_.size(); ++i) {
    const auto& name = slices_[i].parameter.name;
    out.emplace_back(name + ".exp_avg", state_[i].exp_avg);
    out.emplace_back(name + ".exp_avg_sq", state_[i].exp_avg_sq);
    out.emplace_back(name + ".step", at::scalar_tensor(state_[i].step, at::kDouble));
  }
  return out;
}

void AdamW::load_state_dict(const io::NamedTensors& list, const std::string& source) {
  const std::map<std::string, at::Tensor> tensors(list.begin(), list.end());
  std::vector<std::string> problems;
  for (size_t i = 0; i < slices_.size(); ++i) {
    const auto& name = slices_[i].parameter.name;
    for (const char* key : {".exp_avg", ".exp_avg_sq", ".step"}) {
      const auto it = tensors.find(name + key);
      if (it == tensors.end()) {
        problems.push_back("missing " + name + key);
        continue;
      }
      const int64_t want = std::string(key) == ".step" ? 1 : slices_[i].length;
      if (it->second.numel() != want) problems.push_back(name + key + ": " + std::to_string(it->second.numel()) + " elements, expected " + std::to_string(want));
    }
  }
  if (tensors.size() != 3 * slices_.size() && problems.empty())
    problems.push_back(std::to_string(tensors.size()) + " tensors, expected " + std::to_string(3 * slices_.size()) +
                       " (a different model or parameter set)");
  if (!problems.empty()) {
    std::string list;
    for (size_t i = 0; i < problems.size() && i < 10; ++i) list += (i ? "; " : "") + problems[i];
    if (problems.size() > 10) list += "; … (" + std::to_string(problems.size()) + " in all)";
    TRIG_FAIL(source, "optimizer", "optimizer state does not match the model: ", list);
  }
  at::NoGradGuard no_grad;
  for (size_t i = 0; i < slices_.size(); ++i) {
    const auto& name = slices_[i].parameter.name;
    state_[i].exp_avg.copy_(tensors.at(name + ".exp_avg").reshape({-1}));
    state_[i].exp_avg_sq.copy_(tensors.at(name + ".exp_avg_sq").reshape({-1}));
    state_[i].step = tensors.at(name + ".step").item<double>();
  }
}

io::NamedTensors AdamW::flat_state_dict(int64_t length) const {
  auto exp_avg = at::zeros({length}), exp_avg_sq = at::zeros({length});
  int64_t at = 0;
  double step = 0;
  for (size_t i = 0; i < slices_.size(); ++i) {
    const int64_t n = slices_[i].length;
    TORCH_CHECK(at + n <= length, "AdamW::flat_state_dict: ", length, " elements are fewer than the shard holds");
    exp_avg.narrow(0, at, n).copy_(state_[i].exp_avg);
    exp_avg_sq.narrow(0, at, n).copy_(state_[i].exp_avg_sq);
    step = std::max(step, state_[i].step);
    at += n;
  }
  return {{"exp_avg", exp_avg}, {"exp_avg_sq", exp_avg_sq}, {"step", at::scalar_tensor(step, at::kDouble)}};
}

void AdamW::load_flat_state_dict(const io::NamedTensors& tensors, const std::string& source) {
  const auto* exp_avg = io::find_tensor(tensors, "exp_avg");
  const auto* exp_avg_sq = io::find_tensor(tensors, "exp_avg_sq");
  const auto* step = io::find_tensor(tensors, "step");
  TRIG_CHECK(exp_avg && exp_avg_sq && step, source, "optimizer", "a ZeRO-1 shard needs exp_avg, exp_avg_sq and step");
  int64_t total = 0;
  for (const auto& s : slices_) total += s.length;
  TRIG_CHECK(exp_avg->numel() >= total && exp_avg_sq->numel() == exp_avg->numel(), source, "exp_avg", "shard of ",
             exp_avg->numel(), " elements, this rank's slices hold ", total, " (a different model or world size)");
  at::NoGradGuard no_grad;
  int64_t at = 0;
  for (size_t i = 0; i < slices_.size(); ++i) {
    const int64_t n = slices_[i].length;
    state_[i].exp_avg.copy_(exp_avg->narrow(0, at, n));
    state_[i].exp_avg_sq.copy_(exp_avg_sq->narrow(0, at, n));
    state_[i].step = step->item<double>();
    at += n;
  }
}

int64_t AdamW::num_decay() const {
  int64_t n = 0;
  for (const auto& s : slices_) n += decays(s.parameter) ? 1 : 0;
  return n;
}
int64_t AdamW::num_no_decay() const { return static_cast<int64_t>(slices_.size()) - num_decay(); }

double clip_grad_norm(const std::vector<NamedParameter>& parameters, double max_norm) {
  at::NoGradGuard no_grad;
  std::vector<at::Tensor> norms;
  std::vector<at::Tensor> grads;
  for (const auto& p : parameters) {
    if (!p.param.grad().defined()) continue;
    grads.push_back(p.param.grad());
    norms.push_back(p.param.grad().norm(2));
  }
  if (norms.empty()) return 0.0;
  const auto total = at::stack(norms).norm(2);
  const double value = total.item<double>();
  if (!std::isfinite(value) || max_norm <= 0) return value;
  // As clip_grad_norm_ in 1.13: always multiply by the clamped coefficient (1.0 when not clipping).
  const auto coef = (max_norm / (total + 1e-6)).clamp_max(1.0);
  for (auto& g : grads) g.mul_(coef);
  return value;
}

void EmaOptions::check() const {
  TRIG_CHECK(decay >= 0 && decay < 1, "", "train.ema.decay", "must be in [0, 1) (0 = off), got ", decay);
}

WeightEma::WeightEma(const std::vector<NamedParameter>& parameters, const EmaOptions& options)
    : parameters_(parameters), options_(options) {
  options_.check();
  at::NoGradGuard no_grad;
  for (const auto& p : parameters_) averages_.push_back(p.param.detach().clone());
}

double WeightEma::decay_at(int64_t updates) const {
  if (!options_.warmup) return options_.decay;
  const double n = static_cast<double>(updates);
  return std::min(options_.decay, (1.0 + n) / (10.0 + n));
}

void WeightEma::update(int64_t updates) {
  at::NoGradGuard no_grad;
  const double d = decay_at(updates);
  // lerp_(θ, 1 − d) = ema + (1 − d)·(θ − ema), one pass over each tensor.
  for (size_t i = 0; i < parameters_.size(); ++i) averages_[i].lerp_(parameters_[i].param.detach(), 1.0 - d);
}

void WeightEma::swap() {
  at::NoGradGuard no_grad;
  for (size_t i = 0; i < parameters_.size(); ++i) {
    auto live = parameters_[i].param.detach();
    const auto held = live.clone();
    live.copy_(averages_[i]);
    averages_[i].copy_(held);
  }
}

io::NamedTensors WeightEma::averages() const {
  io::NamedTensors out;
  for (size_t i = 0; i < parameters_.size(); ++i) out.emplace_back(parameters_[i].name, averages_[i]);
  return out;
}

void WeightEma::load_averages(const io::NamedTensors& tensors, const std::string& source) {
  at::NoGradGuard no_grad;
  for (size_t i = 0; i < parameters_.size(); ++i) {
    const auto* t = io::find_tensor(tensors, parameters_[i].name);
    TRIG_CHECK(t != nullptr, source, parameters_[i].name, "missing: the weight average has no entry for this parameter");
    TRIG_CHECK(t->sizes() == averages_[i].sizes(), source, parameters_[i].name, "has shape ", t->sizes(), ", expected ",
               averages_[i].sizes());
    TRIG_CHECK(t->scalar_type() == averages_[i].scalar_type(), source, parameters_[i].name, "has dtype ", t->scalar_type(),
               ", expected ", averages_[i].scalar_type());
    averages_[i].copy_(*t);
  }
}

}  // namespace trig::train
