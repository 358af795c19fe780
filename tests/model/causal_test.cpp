// The causal mode (model.causal; docs/streaming.md): the banded batch forward against a dense-mask
// reference, the step path against the causal batch forward, causality, the cache's bounded size,
// the rig-only prior, and the config errors.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/csrc/autograd/autograd.h>

#include <cmath>
#include <string>
#include <vector>

#include "tests/support/shared_data.h"
#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/geometry/transform.h"
#include "trig/model/trig_model.h"

namespace trig::model {
namespace {

constexpr int64_t kCameras = 3, kHeight = 28, kWidth = 42;

ModelOptions causal_options(int64_t window, bool anchor = true, const std::string& scope = "window") {
  auto o = read_options<ModelOptions>(Config::load((test::source_dir() / "configs/model/tiny.yaml").string()), "model");
  o.img_size = 56;
  o.prior.scale = "rig";
  o.causal.enabled = true;
  o.causal.window = window;
  o.causal.anchor = anchor;
  o.causal.rig_scope = scope;
  o.dpt.winograd = false;  // float64 below
  o.dpt.channels_last = false;
  return o;
}

// A model whose every aggregator and camera-head parameter is drawn at a scale where attention and the prior adapters matter
// (the zero-initialised adapters of a fresh model would hide the prior).
TrigModel random_model(const ModelOptions& o, at::ScalarType dtype) {
  at::manual_seed(11);
  TrigModel net(o);
  at::NoGradGuard no_grad;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(5);
  for (auto& item : net->named_parameters()) {
    const auto& name = item.key();
    auto& p = item.value();
    if (name.rfind("depth_head", 0) == 0 || name.rfind("point_head", 0) == 0) continue;  // exp / inv-log heads stay finite
    p.copy_(at::randn(p.sizes(), gen, at::kFloat) * 0.2 + (p.dim() == 1 ? 0.3 : 0.0));
  }
  net->to(dtype);
  net->eval();
  return net;
}

// A 3-camera rig on a vehicle driving a gentle curve: cam_from_ref [1, N·C, 4, 4] (reference = camera
// 0 at timestamp 0) and intrinsics [1, N·C, 3, 3], time-major.
struct Drive {
  at::Tensor cam_from_ref, intrinsics;
};

at::Tensor pose(double yaw, double x, double y, double z) {
  auto m = at::eye(4, at::kDouble);
  m[0][0] = std::cos(yaw);
  m[0][2] = std::sin(yaw);
  m[2][0] = -std::sin(yaw);
  m[2][2] = std::cos(yaw);
  m[0][3] = x;
  m[1][3] = y;
  m[2][3] = z;
  return m;
}

Drive make_drive(int64_t frames, double rig_scale = 1.0) {
  std::vector<at::Tensor> ego_from_cam = {pose(0, 0, 0, 0), pose(0.9, 0.8 * rig_scale, 0, 0.3 * rig_scale),
                                          pose(-0.9, -0.8 * rig_scale, 0, 0.3 * rig_scale)};
  std::vector<at::Tensor> world_from_cam;
  for (int64_t t = 0; t < frames; ++t) {
    const auto world_from_ego = pose(0.05 * t, 0.1 * t, 0.02 * t, 1.2 * t);
    for (int64_t c = 0; c < kCameras; ++c) world_from_cam.push_back(at::matmul(world_from_ego, ego_from_cam[c]));
  }
  const auto w = at::stack(world_from_cam);
  const auto cam_from_ref = at::matmul(geometry::invert_rigid(w), w[0].unsqueeze(0));
  auto k = at::eye(3, at::kDouble);
  k[0][0] = 30;
  k[1][1] = 30;
  k[0][2] = kWidth / 2.0;
  k[1][2] = kHeight / 2.0;
  return {cam_from_ref.unsqueeze(0), k.expand({1, frames * kCameras, 3, 3}).contiguous()};
}

at::Tensor make_images(int64_t frames, uint64_t seed, at::ScalarType dtype) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  return at::rand({1, frames * kCameras, 3, kHeight, kWidth}, gen, at::kDouble).to(dtype);
}

PriorInputs prior_of(const Drive& d, at::ScalarType dtype, bool trajectory = true) {
  return {d.cam_from_ref.to(dtype), d.intrinsics.to(dtype), trajectory};
}

// Every output of a ModelOutputs as named tensors [1, S, ...] (S = views, time-major).
std::vector<std::pair<std::string, at::Tensor>> named(const ModelOutputs& o) {
  std::vector<std::pair<std::string, at::Tensor>> out = {{"depth", o.depth},
                                                         {"depth_conf", o.depth_conf},
                                                         {"world_points", o.world_points},
                                                         {"world_points_conf", o.world_points_conf}};
  for (size_t i = 0; i < o.pose_enc_list.size(); ++i) out.emplace_back("pose_enc_" + std::to_string(i), o.pose_enc_list[i]);
  for (size_t i = 0; i < o.aggregator_layers.size(); ++i)
    if (o.aggregator_layers[i].defined()) out.emplace_back("layer_" + std::to_string(i), o.aggregator_layers[i]);
  return out;
}

// The stream, one timestamp at a time, with every output concatenated over time as the batch has it.
ModelOutputs run_steps(TrigModel& net, const at::Tensor& images, int64_t frames, const std::optional<PriorInputs>& prior,
                       StreamState* keep_state = nullptr) {
  auto state = net->begin_stream(1, kCameras, kHeight, kWidth);
  std::vector<ModelOutputs> steps;
  for (int64_t t = 0; t < frames; ++t) {
    std::optional<PriorInputs> p;
    if (prior)
      p = PriorInputs{prior->cam_from_ref.narrow(1, t * kCameras, kCameras), prior->intrinsics.narrow(1, t * kCameras, kCameras),
                      prior->trajectory};
    steps.push_back(net->step(images.narrow(1, t * kCameras, kCameras), state, p, /*keep_all_layers=*/true));
  }
  ModelOutputs out;
  const auto cat = [&](const std::function<at::Tensor(const ModelOutputs&)>& get) {
    std::vector<at::Tensor> parts;
    for (const auto& s : steps) parts.push_back(get(s));
    return at::cat(parts, 1);
  };
  out.depth = cat([](const ModelOutputs& o) { return o.depth; });
  out.depth_conf = cat([](const ModelOutputs& o) { return o.depth_conf; });
  out.world_points = cat([](const ModelOutputs& o) { return o.world_points; });
  out.world_points_conf = cat([](const ModelOutputs& o) { return o.world_points_conf; });
  for (size_t i = 0; i < steps[0].pose_enc_list.size(); ++i)
    out.pose_enc_list.push_back(cat([i](const ModelOutputs& o) { return o.pose_enc_list[i]; }));
  for (size_t i = 0; i < steps[0].aggregator_layers.size(); ++i)
    out.aggregator_layers.push_back(cat([i](const ModelOutputs& o) { return o.aggregator_layers[i]; }));
  out.scale = steps.back().scale;
  out.metric = steps.back().metric;
  if (keep_state) *keep_state = std::move(state);
  return out;
}

double relative_error(const at::Tensor& a, const at::Tensor& b) {
  const double scale = b.abs().max().item<double>();
  return (a - b).abs().max().item<double>() / std::max(scale, 1e-300);
}

void expect_equal(const ModelOutputs& step, const ModelOutputs& batch, double tolerance, const std::string& what) {
  const auto a = named(step), b = named(batch);
  ASSERT_EQ(a.size(), b.size()) << what;
  ASSERT_FALSE(a.empty());
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].second.sizes(), b[i].second.sizes()) << what << " " << a[i].first;
    EXPECT_LE(relative_error(a[i].second, b[i].second), tolerance) << what << " " << a[i].first;
  }
}

// The rows of timestamps [begin, end) of an output [1, S, ...].
at::Tensor rows(const at::Tensor& x, int64_t begin, int64_t end) { return x.narrow(1, begin * kCameras, (end - begin) * kCameras); }

TEST(BandedAttention, EqualsTheDenseMaskedReferenceInValueAndGradient) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(3);
  const int64_t blk = 5, frames = 7;
  for (const auto& band : {TimeBand{blk, 2, true}, TimeBand{blk, 2, false}, TimeBand{blk, 0, true}, TimeBand{blk, 10, true}}) {
    auto q = at::randn({2, 3, frames * blk, 8}, gen, at::kDouble).requires_grad_(true);
    auto k = at::randn({2, 3, frames * blk, 8}, gen, at::kDouble).requires_grad_(true);
    auto v = at::randn({2, 3, frames * blk, 8}, gen, at::kDouble).requires_grad_(true);
    // Brute force: the (T·blk)² mask of "key timestamp visible from query timestamp".
    auto mask = at::zeros({frames * blk, frames * blk}, at::kBool);
    for (int64_t i = 0; i < frames * blk; ++i)
      for (int64_t j = 0; j < frames * blk; ++j) {
        const int64_t tq = i / blk, tk = j / blk;
        mask[i][j] = tk <= tq && (tk >= tq - band.window || (band.anchor && tk == 0));
      }
    const auto scores = at::matmul(q, k.transpose(-2, -1)) / std::sqrt(8.0);
    const auto reference = at::matmul(at::softmax(scores.masked_fill(~mask, -INFINITY), -1), v);
    const auto banded = banded_attention(q, k, v, band, AttentionKernel::kMaterialized);
    EXPECT_LE(relative_error(banded, reference), 1e-13) << "window " << band.window << " anchor " << band.anchor;
    const auto w = at::randn(reference.sizes(), gen, at::kDouble);
    const auto g_ref = torch::autograd::grad({(reference * w).sum()}, {q, k, v});
    const auto g_band = torch::autograd::grad({(banded * w).sum()}, {q, k, v});
    for (size_t i = 0; i < 3; ++i) EXPECT_LE(relative_error(g_band[i], g_ref[i]), 1e-12) << "gradient " << i;
  }
}

TEST(KvRing, SlotsCycleAndTheValidSlotsArePrefixes) {
  const KvRing ring(1, 1, 2, 4, TimeBand{2, 3, true}, at::kFloat);
  EXPECT_EQ(ring.slots(), 5);
  const std::vector<int64_t> slots = {0, 1, 2, 3, 4, 1, 2, 3, 4, 1}, valid = {1, 2, 3, 4, 5, 5, 5, 5, 5, 5};
  for (int64_t t = 0; t < 10; ++t) {
    EXPECT_EQ(ring.slot_of(t), slots[t]) << t;
    EXPECT_EQ(ring.valid_after(t), valid[t]) << t;
  }
  const KvRing plain(1, 1, 2, 4, TimeBand{2, 1, false}, at::kFloat);
  EXPECT_EQ(plain.slots(), 2);
  for (int64_t t = 0; t < 6; ++t) EXPECT_EQ(plain.slot_of(t), t % 2);
  EXPECT_EQ(plain.valid_after(0), 1);
  EXPECT_EQ(plain.valid_after(5), 2);
}

// K >= N: the band is the full causal mask, and the stream reproduces every output, the camera
// head's four iterations and every aggregator layer included.
TEST(CausalStep, EqualsTheCausalBatchForwardFloat64AndFloat32) {
  const int64_t n = 6;
  for (const auto dtype : {at::kDouble, at::kFloat}) {
    auto net = random_model(causal_options(/*window=*/8), dtype);
    const auto images = make_images(n, 1, dtype);
    const auto prior = prior_of(make_drive(n), dtype);
    at::NoGradGuard no_grad;
    const auto batch = net->forward(images, n, prior, /*keep_all_layers=*/true);
    const auto step = run_steps(net, images, n, prior);
    expect_equal(step, batch, dtype == at::kDouble ? 1e-10 : 1e-5, dtype == at::kDouble ? "float64" : "float32");
    EXPECT_LE(relative_error(step.scale, batch.scale), 1e-12);
    // Without a prior too.
    expect_equal(run_steps(net, images, n, std::nullopt), net->forward(images, n, std::nullopt, true),
                 dtype == at::kDouble ? 1e-10 : 1e-5, "no prior");
  }
}

// K = 2 < N = 8: the stream still equals the (banded) batch forward; timestamps up to K + 1 see the
// same keys as with K >= N and are equal to it, later ones must differ (the band is applied).
TEST(CausalStep, ANarrowWindowEqualsItsBatchAndDiffersFromTheFullWindow) {
  const int64_t n = 8, k = 2;
  const auto images = make_images(n, 2, at::kDouble);
  const auto prior = prior_of(make_drive(n), at::kDouble);
  at::NoGradGuard no_grad;
  auto narrow = random_model(causal_options(k), at::kDouble);
  auto full = random_model(causal_options(n), at::kDouble);
  const auto batch = narrow->forward(images, n, prior, true);
  expect_equal(run_steps(narrow, images, n, prior), batch, 1e-10, "K=2");
  const auto wide = full->forward(images, n, prior, true);
  const auto a = named(batch), b = named(wide);
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_LE(relative_error(rows(a[i].second, 0, k + 2), rows(b[i].second, 0, k + 2)), 1e-12) << a[i].first;
    EXPECT_GT(relative_error(rows(a[i].second, k + 2, n), rows(b[i].second, k + 2, n)), 1e-6) << a[i].first;
  }
  // The other two band shapes: without the anchor, and the Rig layers over the current timestamp only.
  for (const auto& o : {causal_options(k, /*anchor=*/false), causal_options(k, true, "timestamp")}) {
    auto net = random_model(o, at::kDouble);
    expect_equal(run_steps(net, images, n, prior), net->forward(images, n, prior, true), 1e-10,
                 "anchor " + std::to_string(o.causal.anchor) + " scope " + o.causal.rig_scope);
  }
}

TEST(CausalBatch, ChangingTimestampTPlusOneLeavesEarlierOutputsBitIdentical) {
  const int64_t n = 6, changed = 3;
  auto net = random_model(causal_options(2), at::kFloat);
  const auto images = make_images(n, 3, at::kFloat);
  auto other = images.clone();
  other.narrow(1, changed * kCameras, kCameras).copy_(make_images(1, 9, at::kFloat));
  auto drive = make_drive(n);
  auto drive2 = make_drive(n);
  drive2.cam_from_ref.narrow(1, changed * kCameras, kCameras).select(-1, 3).narrow(-1, 0, 3).add_(0.5);
  at::NoGradGuard no_grad;
  const auto a = named(net->forward(images, n, prior_of(drive, at::kFloat), true));
  const auto b = named(net->forward(other, n, prior_of(drive2, at::kFloat), true));
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_TRUE(at::equal(rows(a[i].second, 0, changed), rows(b[i].second, 0, changed))) << a[i].first;
    EXPECT_FALSE(at::equal(rows(a[i].second, changed, changed + 1), rows(b[i].second, changed, changed + 1))) << a[i].first;
  }
}

// The cache is allocated once: after 50, 100 and 200 steps (K = 8) its bytes equal the formula and
// the buffers are the same allocations.
// `steps` timestamps through a window of 8 (10 slots): the cache keeps its formula's size and its
// buffers' addresses however often the ring wraps.
void expect_fixed_cache(int64_t steps) {
  const int64_t window = 8;
  const auto o = causal_options(window);
  auto net = random_model(o, at::kFloat);
  at::NoGradGuard no_grad;
  auto state = net->begin_stream(1, kCameras, kHeight, kWidth);
  const int64_t slots = window + 2, tokens = 1 + o.num_register_tokens + (kHeight / 14) * (kWidth / 14), f = 4;
  int64_t temporal = 0, global = 0;
  for (const auto& layer : net->aggregator->schedule())
    for (auto kind : layer) {
      temporal += kind == BlockKind::kTemporal;
      global += kind == BlockKind::kGlobal;
    }
  ASSERT_GT(temporal, 0);
  ASSERT_GT(global, 0);
  // K and V of: each temporal block (C streams × slots × P' tokens × D), each global block (one stream ×
  // slots × C·P' tokens × D), each (iteration, trunk block) of the camera head (slots × C tokens × 2D).
  const int64_t expected = 2 * f *
                           ((temporal + global) * kCameras * slots * tokens * o.embed_dim +
                            o.camera_head.iterations * o.camera_head.trunk_depth * slots * kCameras * 2 * o.embed_dim);
  EXPECT_EQ(state.cache_bytes(), expected);
  const void* first = state.aggregator.rings[0][1].keys.data_ptr();
  const auto images = make_images(1, 4, at::kFloat);
  const auto drive = make_drive(1);
  for (int64_t t = 1; t <= steps; ++t) {
    (void)net->step(images, state, prior_of(drive, at::kFloat));
    if (t == steps / 4 || t == steps / 2 || t == steps) {
      EXPECT_EQ(state.cache_bytes(), expected) << t;
      EXPECT_EQ(state.aggregator.rings[0][1].keys.data_ptr(), first) << t;
      EXPECT_EQ(state.timestamps(), t);
    }
  }
}

// The default tier: 60 timestamps (the ring wraps 6 times); the slow tier: 200.
TEST(CausalStep, TheCacheHasAFixedSizeThatEqualsItsFormula) { expect_fixed_cache(60); }
TEST(SlowCausalStep, TheCacheHasAFixedSizeThatEqualsItsFormula) { expect_fixed_cache(200); }

// With the trajectory dropped, no input carries the ego poses: perturbing every view after
// timestamp 0 changes nothing, while perturbing the trajectory with it kept does (so the check can
// fail). The scale stays the rig's: a rig twice as wide doubles the metric depth.
TEST(RigOnlyPrior, IgnoresTheEgoPosesAndStaysMetricThroughTheRig) {
  const int64_t n = 4;
  auto net = random_model(causal_options(8), at::kDouble);
  const auto images = make_images(n, 5, at::kDouble);
  const auto drive = make_drive(n);
  auto moved = make_drive(n);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(8);
  moved.cam_from_ref.narrow(1, kCameras, (n - 1) * kCameras).select(-1, 3).narrow(-1, 0, 3).add_(
      at::randn({1, (n - 1) * kCameras, 3}, gen, at::kDouble));
  at::NoGradGuard no_grad;
  const auto rig = net->forward(images, n, prior_of(drive, at::kDouble, false), true);
  const auto rig_moved = net->forward(images, n, prior_of(moved, at::kDouble, false), true);
  const auto a = named(rig), b = named(rig_moved);
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(at::equal(a[i].second, b[i].second)) << a[i].first;
  const auto full = named(net->forward(images, n, prior_of(drive, at::kDouble), true));
  const auto full_moved = named(net->forward(images, n, prior_of(moved, at::kDouble), true));
  EXPECT_GT(relative_error(full_moved[0].second, full[0].second), 1e-6) << "the trajectory prior has no effect";
  EXPECT_GT(relative_error(full[0].second, a[0].second), 1e-6) << "dropping the trajectory changes nothing";
  // The step path takes the rig-only prior the same way.
  expect_equal(run_steps(net, images, n, prior_of(moved, at::kDouble, false)), rig, 1e-10, "rig-only step");

  const auto wide = net->forward(images, n, prior_of(make_drive(n, 2.0), at::kDouble, false), true);
  EXPECT_TRUE(rig.metric && wide.metric);
  EXPECT_NEAR(wide.scale.item<double>(), 2 * rig.scale.item<double>(), 1e-12);
  EXPECT_LE(relative_error(wide.metric_depth(), 2 * rig.metric_depth()), 1e-12);
  EXPECT_LE(relative_error(wide.depth, rig.depth), 1e-12);  // the normalised output does not move
}

// The reference camera's trajectory at frame 0 is the identity by definition, so the rig-only prior
// keeps its embedding and drops frames 1..T−1 only: without it, the views of one camera at frames 0
// and 1 get the same tokens and only the images tell which is earlier (the recipe's model learned the
// direction of the ego motion but drove its length to zero: docs/learning.md, "Rig only"). With the
// trajectory encoder's weight zeroed, z_traj is its bias b wherever it is kept: the rig-only output
// differs from the one with b = 0 too (so frame 0 is kept) and from the full prior (so later frames
// are not).
TEST(RigOnlyPrior, KeepsFrameZerosTrajectoryAndDropsTheLaterFrames) {
  auto o = causal_options(8);
  o.causal.enabled = false;
  auto net = random_model(o, at::kDouble);
  const int64_t n = 3;
  const auto images = make_images(n, 5, at::kDouble);
  const auto drive = make_drive(n);
  at::NoGradGuard no_grad;
  net->aggregator->traj_encoder->weight.zero_();
  const auto rig = net->forward(images, n, prior_of(drive, at::kDouble, false)).pose_enc;
  const auto full = net->forward(images, n, prior_of(drive, at::kDouble)).pose_enc;
  net->aggregator->traj_encoder->bias.zero_();
  const auto none_kept = net->forward(images, n, prior_of(drive, at::kDouble, false)).pose_enc;
  EXPECT_GT(relative_error(rig, none_kept), 1e-6) << "frame 0's trajectory embedding was dropped";
  EXPECT_GT(relative_error(rig, full), 1e-6) << "the later frames' trajectory embedding was kept";
}

// With the rig only, the ego motion can come from nothing but the images, so the predicted translation
// of timestamp 1 must depend on timestamp 1's images: at a fresh initialisation (as training starts)
// its gradient with respect to them is not zero, and of the order of its gradient with respect to
// timestamp 0's images (docs/learning.md, "The step length").
TEST(RigOnlyPrior, TheLaterTimestampsPredictedMotionDependsOnItsImages) {
  auto o = causal_options(8);
  o.causal.enabled = false;
  at::manual_seed(3);
  TrigModel net(o);
  net->to(at::kDouble);
  net->eval();
  const int64_t n = 2;
  const auto images = make_images(n, 7, at::kDouble).requires_grad_(true);
  const auto out = net->forward(images, n, prior_of(make_drive(n), at::kDouble, false));
  // Camera 0 at timestamp 1: view kCameras; the encoding's first 3 entries are its translation.
  out.pose_enc.select(1, kCameras).narrow(-1, 0, 3).sum().backward();
  const auto g = images.grad();
  const double later = g.narrow(1, kCameras, kCameras).norm().item<double>();
  const double first = g.narrow(1, 0, kCameras).norm().item<double>();
  std::printf("d t(1) / d images: timestamp 1 %.3e, timestamp 0 %.3e\n", later, first);
  EXPECT_GT(later, 0.0);
  EXPECT_GT(later, 1e-3 * first);
}

TEST(CausalConfig, BadSettingsAreErrorsNamingTheKey) {
  const std::string tiny = (test::source_dir() / "configs/model/tiny.yaml").string();
  using Overrides = std::vector<std::string>;
  for (const auto& [sets, key] : std::vector<std::pair<Overrides, std::string>>{
           {{"model.causal.enabled=true", "model.prior.scale=clip"}, "must be rig in causal mode"},
           {{"model.causal.enabled=true", "model.causal.window=-1"}, "causal.window"},
           {{"model.causal.rig_scope=frame"}, "causal.rig_scope"},
           {{"model.prior.scale=rigg"}, "prior.scale"},
           {{"model.prior.traj_dropout=0.5", "model.prior.scale=clip"}, "prior.traj_dropout"},
           {{"model.prior.traj_dropout=1.5"}, "prior.traj_dropout"},
           {{"model.prior.traj_dropout=0.5", "model.prior.type=entangled"}, "prior.traj_dropout"}}) {
    try {
      (void)read_options<ModelOptions>(Config::load(tiny, sets), "model");
      ADD_FAILURE() << "accepted " << sets.back();
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(key), std::string::npos) << sets.back() << ": " << e.what();
    }
  }
  auto o = causal_options(2);
  o.causal.enabled = false;
  TrigModel plain(o);
  try {
    (void)plain->begin_stream(1, kCameras, kHeight, kWidth);
    ADD_FAILURE() << "a non-causal model began a stream";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("model.causal.enabled"), std::string::npos) << e.what();
  }
  // A window that would not fit in memory (a typo: 10⁸ timestamps) is refused before any allocation,
  // with the bytes it would take; the meta-tensor estimate equals the real cache's size.
  auto huge = causal_options(100000000);
  TrigModel typo(huge);
  try {
    (void)typo->begin_stream(1, kCameras, kHeight, kWidth);
    ADD_FAILURE() << "a window of 1e8 timestamps was allocated";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("model.causal.window"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("MiB of key/value cache"), std::string::npos) << e.what();
  }
  // A rig-only prior on a model with the clip scale.
  o.prior.scale = "clip";
  TrigModel clip_scale(o);
  at::NoGradGuard no_grad;
  EXPECT_THROW(clip_scale->forward(make_images(2, 1, at::kFloat), 2, prior_of(make_drive(2), at::kFloat, false)), Error);
}

}  // namespace
}  // namespace trig::model
