// AdamW, OneCycle and gradient clipping against PyTorch (trig/train/optim.h).

#include <gtest/gtest.h>
#include <torch/optim/adamw.h>

#include <cmath>

#include "trig/core/error.h"
#include "trig/train/optim.h"

namespace trig::train {
namespace {

OptimOptions schedule_options(double pct, double div, double final_div, const std::string& anneal, bool three_phase, bool cycle) {
  OptimOptions o;
  o.lr = 1e-4;
  o.pct_start = pct;
  o.div_factor = div;
  o.final_div_factor = final_div;
  o.anneal = anneal;
  o.three_phase = three_phase;
  o.cycle_momentum = cycle;
  return o;
}

// The reference values were produced by torch.optim.lr_scheduler.OneCycleLR (PyTorch 1.13) driving
// torch.optim.AdamW(lr=1e-4, betas=(0.9, 0.95)): param_groups[0]["lr"] and ["betas"][0] before each
// optimizer.step(), for the settings named in each table.
void expect_schedule(const OptimOptions& o, int64_t total, const std::vector<double>& lr, const std::vector<double>& beta1) {
  LearningRateSchedule s(o, total);
  ASSERT_EQ(static_cast<int64_t>(lr.size()), total);
  for (int64_t k = 0; k < total; ++k) {
    const auto v = s.at(k);
    EXPECT_NEAR(v.lr, lr[k], 4e-16 * lr[k]) << "step " << k;  // at most one or two ulps from Python's doubles
    if (!beta1.empty()) {
      EXPECT_NEAR(v.beta1, beta1[k], 1e-15) << "step " << k;
    }
  }
}

TEST(OneCycle, PaperSettingsMatchPyTorch) {
  // total 20, pct 0.1, div 100, final div 100, cos (the paper's settings on a short run).
  expect_schedule(schedule_options(0.1, 100, 100, "cos", false, false), 20,
                  {9.999999999999972e-07, 0.0001, 9.924046361184534e-05, 9.69849325761915e-05, 9.330194006220303e-05,
                   8.830339193373331e-05, 8.214116654627853e-05, 7.50025e-05, 6.710429706556682e-05, 5.86865406424582e-05,
                   5.0005000000000007e-05, 4.132345935754182e-05, 3.29057029344332e-05, 2.5007500000000014e-05,
                   1.7868833453721466e-05, 1.17066080662667e-05, 6.708059937796988e-06, 3.025067423808514e-06,
                   7.695363881546601e-07, 1e-08},
                  std::vector<double>(20, 0.9));
}

TEST(OneCycle, MomentumCyclingMatchesPyTorch) {
  // total 7, pct 0.3, div 25, final div 1e4 (PyTorch's defaults), cos, cycle_momentum on.
  expect_schedule(schedule_options(0.3, 25, 1e4, "cos", false, true), 7,
                  {4.000000000000002e-06, 9.805566273349587e-05, 9.190443762697106e-05, 6.726838364805451e-05,
                   3.577387757396571e-05, 9.92967918932656e-06, 3.9999999999999996e-10},
                  {0.95, 0.8520253513192751, 0.858095594755408, 0.8827317472789346, 0.9142263793315516, 0.9400706810933978, 0.95});
}

TEST(OneCycle, ThreePhaseLinearMatchesPyTorch) {
  // total 12, pct 0.25, div 10, final div 100, linear, three_phase, cycle_momentum on.
  expect_schedule(schedule_options(0.25, 10, 100, "linear", true, true), 12,
                  {1e-05, 5.5e-05, 0.0001, 5.5e-05, 9.999999999999999e-06, 8.585714285714286e-06, 7.1714285714285725e-06,
                   5.757142857142858e-06, 4.342857142857144e-06, 2.928571428571429e-06, 1.5142857142857158e-06,
                   1.0000000000000074e-07},
                  {0.95, 0.8999999999999999, 0.85, 0.8999999999999999, 0.95, 0.95, 0.95, 0.95, 0.95, 0.95, 0.95, 0.95});
}

TEST(OneCycle, PaperLengthMatchesPyTorch) {
  // The paper's 40K steps: warm-up ends at step 3999, the minimum lr 1e-4/100/100 is reached at the end.
  LearningRateSchedule s(schedule_options(0.1, 100, 100, "cos", false, false), 40000);
  const std::vector<std::pair<int64_t, double>> ref = {{0, 9.999999999999972e-07},   {1, 1.0000152746799014e-06},
                                                       {3999, 0.0001},               {4000, 9.999999980963316e-05},
                                                       {4001, 9.999999923853262e-05}, {20000, 5.868224400466292e-05},
                                                       {39998, 1.0000190366846247e-08}, {39999, 1e-08}};
  for (const auto& [k, lr] : ref) EXPECT_NEAR(s.at(k).lr, lr, 4e-16 * lr) << "step " << k;
  EXPECT_THROW(s.at(40001), trig::Error);
  OptimOptions constant;
  constant.schedule = "constant";
  EXPECT_EQ(LearningRateSchedule(constant, 10).at(7).lr, constant.lr);
}

TEST(AdamW, ParameterGroupsExcludeOneDimensionalTensors) {
  EXPECT_TRUE(decays({"blocks.0.attn.qkv.weight", at::zeros({4, 4})}));
  EXPECT_TRUE(decays({"aggregator.camera_token", at::zeros({1, 2, 1, 8})}));
  EXPECT_FALSE(decays({"blocks.0.attn.qkv.bias", at::zeros({4})}));
  EXPECT_FALSE(decays({"blocks.0.norm1.weight", at::zeros({4})}));
  EXPECT_FALSE(decays({"blocks.0.ls1.gamma", at::zeros({4})}));
}

TEST(AdamW, MatchesTorchAdamWStepForStep) {
  at::manual_seed(0);
  auto w1 = at::randn({5, 3}).requires_grad_(true), b1 = at::randn({3}).requires_grad_(true);
  auto w2 = w1.detach().clone().requires_grad_(true), b2 = b1.detach().clone().requires_grad_(true);
  OptimOptions o;
  o.weight_decay = 0.05;
  AdamW ours(std::vector<NamedParameter>{{"w", w1}, {"b", b1}}, o);
  // The reference: two param groups, weight decay only on the matrix.
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(std::vector<at::Tensor>{w2}, std::make_unique<torch::optim::AdamWOptions>(
                                                       torch::optim::AdamWOptions(1e-3).betas({0.9, 0.95}).eps(1e-8).weight_decay(0.05)));
  groups.emplace_back(std::vector<at::Tensor>{b2}, std::make_unique<torch::optim::AdamWOptions>(
                                                       torch::optim::AdamWOptions(1e-3).betas({0.9, 0.95}).eps(1e-8).weight_decay(0.0)));
  torch::optim::AdamW reference(std::move(groups));
  LearningRateSchedule schedule(o, 6);
  for (int step = 0; step < 6; ++step) {
    const auto x = at::randn({7, 5});
    for (auto* p : {&w1, &b1, &w2, &b2}) p->mutable_grad().reset();
    (x.matmul(w1) + b1).pow(2).sum().backward();
    (x.matmul(w2) + b2).pow(2).sum().backward();
    const double lr = schedule.at(step).lr;
    for (auto& g : reference.param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);
    ours.step(lr, o.beta1);
    reference.step();
    EXPECT_TRUE(at::equal(w1, w2)) << "step " << step << " max diff " << (w1 - w2).abs().max().item<double>();
    EXPECT_TRUE(at::equal(b1, b2)) << "step " << step;
  }
  EXPECT_EQ(ours.num_decay(), 1);
  EXPECT_EQ(ours.num_no_decay(), 1);
}

TEST(AdamW, StateRoundTripAndStrictLoad) {
  auto w = at::ones({4, 2}).requires_grad_(true);
  OptimOptions o;
  AdamW a(std::vector<NamedParameter>{{"w", w}}, o);
  w.mutable_grad() = at::full({4, 2}, 0.5);
  a.step(1e-3, 0.9);
  const auto state = a.state_dict();
  EXPECT_EQ((*io::find_tensor(state, "w.step")).item<double>(), 1.0);
  auto w2 = at::ones({4, 2}).requires_grad_(true);
  AdamW b(std::vector<NamedParameter>{{"w", w2}}, o);
  b.load_state_dict(state, "opt.safetensors");
  const auto loaded = b.state_dict();
  EXPECT_TRUE(at::equal(*io::find_tensor(loaded, "w.exp_avg"), *io::find_tensor(state, "w.exp_avg")));
  // A slice (ZeRO-1) holds only its elements.
  AdamW sliced(std::vector<AdamW::Slice>{{{"w", w2}, 2, 4}}, o);
  const auto sliced_state = sliced.state_dict();
  EXPECT_EQ(io::find_tensor(sliced_state, "w.exp_avg")->numel(), 4);
  try {
    sliced.load_state_dict(state, "opt.safetensors");
    FAIL() << "a state of another shape must not load";
  } catch (const trig::Error& e) {
    EXPECT_NE(std::string(e.what()).find("opt.safetensors"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("8 elements, expected 4"), std::string::npos) << e.what();
  }
  io::NamedTensors missing;
  for (const auto& kv : state)
    if (kv.first != "w.exp_avg_sq") missing.push_back(kv);
  EXPECT_THROW(b.load_state_dict(missing, "opt.safetensors"), trig::Error);
}

TEST(AdamW, SliceUpdatesOnlyItsElements) {
  // Two slices of one parameter updated apart equal the whole parameter updated at once.
  auto whole = at::arange(6, at::kFloat).requires_grad_(true);
  auto parts = whole.detach().clone().requires_grad_(true);
  const auto grad = at::tensor({0.1f, -0.2f, 0.3f, 0.4f, -0.5f, 0.6f});
  whole.mutable_grad() = grad.clone();
  parts.mutable_grad() = grad.clone();
  OptimOptions o;
  AdamW a(std::vector<NamedParameter>{{"p", whole}}, o);
  AdamW b(std::vector<AdamW::Slice>{{{"p", parts}, 0, 2}, {{"p", parts}, 2, 4}}, o);
  a.step(1e-2, 0.9);
  b.step(1e-2, 0.9);
  EXPECT_TRUE(at::equal(whole, parts));
}

TEST(ClipGradNorm, MatchesTheDefinition) {
  auto a = at::zeros({2}).requires_grad_(true), b = at::zeros({2}).requires_grad_(true);
  a.mutable_grad() = at::tensor({3.0f, 0.0f});
  b.mutable_grad() = at::tensor({0.0f, 4.0f});
  const double n = clip_grad_norm({{"a", a}, {"b", b}}, 1.0);
  EXPECT_NEAR(n, 5.0, 1e-6);
  // Scaled by 1/(5 + 1e-6).
  EXPECT_NEAR(a.grad()[0].item<double>(), 3.0 / (5.0 + 1e-6), 1e-6);
  EXPECT_NEAR(b.grad()[1].item<double>(), 4.0 / (5.0 + 1e-6), 1e-6);
  // Below the threshold: unchanged.
  a.mutable_grad() = at::tensor({0.3f, 0.0f});
  b.mutable_grad() = at::tensor({0.0f, 0.4f});
  EXPECT_NEAR(clip_grad_norm({{"a", a}, {"b", b}}, 1.0), 0.5, 1e-6);
  EXPECT_FLOAT_EQ(a.grad()[0].item<float>(), 0.3f);
  // Non-finite: reported, gradients untouched.
  a.mutable_grad() = at::tensor({NAN, 0.0f});
  EXPECT_FALSE(std::isfinite(clip_grad_norm({{"a", a}}, 1.0)));
}


TEST(WeightEma, FixedDecayIsTheClosedFormOfAKnownSequence) {
  // θ_k = k for k = 1..5 after updates from θ_0 = 0 (the initial copy), decay 0.5 without warm-up:
  // ema_n = Σ_k (1 − d)·d^(n−k)·θ_k + d^n·θ_0.
  auto p = at::zeros({3}, at::kDouble).requires_grad_(true);
  EmaOptions o;
  o.decay = 0.5;
  o.warmup = false;
  WeightEma ema({{"p", p}}, o);
  double expected = 0;
  for (int k = 1; k <= 5; ++k) {
    p.detach().fill_(k);
    ema.update(k - 1);
    expected = 0.5 * expected + 0.5 * k;
  }
  EXPECT_DOUBLE_EQ(expected, 0.5 * 1 / 16 + 0.5 * 2 / 8.0 + 0.5 * 3 / 4.0 + 0.5 * 4 / 2.0 + 0.5 * 5);  // 4.03125
  const auto avg = ema.averages();
  ASSERT_EQ(avg.size(), 1u);
  EXPECT_EQ(avg[0].first, "p");
  EXPECT_TRUE(at::allclose(avg[0].second, at::full({3}, expected, at::kDouble), 0, 1e-15));
  // A constant sequence stays itself.
  WeightEma constant({{"p", p}}, o);
  for (int k = 0; k < 4; ++k) constant.update(k);
  EXPECT_TRUE(at::equal(constant.averages()[0].second, p.detach()));
}

TEST(WeightEma, WarmupFollowsTheRunningMeanFirstAndTheDecayLater) {
  EmaOptions o;
  o.decay = 0.999;
  WeightEma ema({{"p", at::zeros({1}, at::kDouble)}}, o);
  EXPECT_DOUBLE_EQ(ema.decay_at(0), 0.1);            // (1 + 0) / (10 + 0)
  EXPECT_DOUBLE_EQ(ema.decay_at(10), 11.0 / 20.0);
  EXPECT_DOUBLE_EQ(ema.decay_at(100000), 0.999);     // capped
  o.warmup = false;
  EXPECT_DOUBLE_EQ(WeightEma({{"p", at::zeros({1})}}, o).decay_at(0), 0.999);
  // With warm-up the first update keeps 90 % of the new value: the initialisation fades at once.
  auto p = at::zeros({2}, at::kDouble);
  o.warmup = true;
  WeightEma w({{"p", p}}, o);
  p.fill_(10);
  w.update(0);
  EXPECT_DOUBLE_EQ(w.averages()[0].second[0].item<double>(), 9.0);
}

TEST(WeightEma, SwapExchangesAndRestoresAndLoadingIsStrict) {
  auto p = at::tensor({1.0, 2.0}, at::kDouble);
  EmaOptions o;
  o.decay = 0.5;
  o.warmup = false;
  WeightEma ema({{"p", p}}, o);
  p.fill_(5);
  ema.update(0);  // average 3, 3.5
  ema.swap();
  EXPECT_TRUE(at::equal(p, at::tensor({3.0, 3.5}, at::kDouble)));
  EXPECT_TRUE(at::equal(ema.averages()[0].second, at::full({2}, 5.0, at::kDouble)));
  ema.swap();
  EXPECT_TRUE(at::equal(p, at::full({2}, 5.0, at::kDouble)));
  ema.load_averages({{"p", at::tensor({7.0, 8.0}, at::kDouble)}}, "ckpt/model.safetensors");
  EXPECT_TRUE(at::equal(ema.averages()[0].second, at::tensor({7.0, 8.0}, at::kDouble)));
  try {
    ema.load_averages({{"q", at::zeros({2}, at::kDouble)}}, "ckpt/model.safetensors");
    FAIL() << "a missing average was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("ckpt/model.safetensors"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("p"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ema.load_averages({{"p", at::zeros({3}, at::kDouble)}}, "ckpt/model.safetensors"), Error);  // shape
  EXPECT_THROW(ema.load_averages({{"p", at::zeros({2}, at::kFloat)}}, "ckpt/model.safetensors"), Error);   // dtype
  o.decay = 1.0;
  EXPECT_THROW(o.check(), Error);
  o.decay = -0.1;
  EXPECT_THROW(o.check(), Error);
}

}  // namespace
}  // namespace trig::train
