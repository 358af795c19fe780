#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/csrc/autograd/autograd.h>
#include <torch/version.h>

#include <iostream>

#include <set>
#include <string>
#include <utility>
#include <vector>

#include "tests/support/process.h"
#include "tests/support/shared_data.h"
#include "trig/core/compat.h"
#include "trig/core/config.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/transform.h"
#include "trig/model/aggregator.h"
#include "trig/model/trig_model.h"
#include "trig/model/weights.h"

namespace trig::model {
namespace {

at::Tensor randn(at::IntArrayRef shape, uint64_t seed) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  return at::randn(shape, gen, at::kFloat);
}

Block small_block() {
  at::manual_seed(7);  // a fixed block, so that no attention weight is accidentally negligible
  BlockOptions o;
  o.dim = 16;
  o.num_heads = 2;
  o.qk_norm = true;
  o.rope_frequency = 100;
  o.init_values = 0.5;
  return Block(o);
}

// Which views of [B·S, P', D] differ between two outputs.
std::set<int64_t> changed_views(const at::Tensor& a, const at::Tensor& b) {
  std::set<int64_t> out;
  const auto diff = (a - b).abs().amax({1, 2});
  for (int64_t i = 0; i < diff.size(0); ++i) {
    if (diff[i].item<double>() > 0) out.insert(i);  // unmixed views stay bit-identical
  }
  return out;
}

ModelOptions tiny_options() {
  const auto cfg = Config::load((test::source_dir() / "configs/model/tiny.yaml").string());
  auto o = read_options<ModelOptions>(cfg, "model");
  o.img_size = 56;  // a 4×4 pos_embed grid keeps the test fast
  return o;
}

// Every option a division depends on is checked before it is divided by (a head count of 0 was a
// division by zero, found by fuzz_config_yaml), and 2·embed_dim is formed without int64 overflow.
TEST(ModelOptions, BadValuesAreErrorsNamingTheKey) {
  const std::string tiny = (test::source_dir() / "configs/model/tiny.yaml").string();
  EXPECT_NO_THROW(read_options<ModelOptions>(Config::load(tiny), "model"));
  using Overrides = std::vector<std::string>;
  for (const auto& [sets, key] : std::vector<std::pair<Overrides, std::string>>{
           {{"model.camera_head.num_heads=0"}, "camera_head.num_heads"},
           {{"model.camera_head.num_heads=-3"}, "camera_head.num_heads"},
           {{"model.backbone.num_heads=0"}, "backbone.num_heads"},
           {{"model.backbone.depth=0"}, "backbone.depth"},
           {{"model.num_heads=0"}, "num_heads"},
           {{"model.patch_size=0"}, "img_size"},
           // 2^62 passes every check before; 2·embed_dim = 2^63 wrapped to -2^63 in int64.
           {{"model.embed_dim=4611686018427387904", "model.camera_head.num_heads=3"},
            "2·embed_dim (9223372036854775808) must be divisible by it, got 3"}}) {
    try {
      (void)read_options<ModelOptions>(Config::load(tiny, sets), "model");
      ADD_FAILURE() << "accepted " << sets.front();
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(key), std::string::npos) << sets.front() << ": " << e.what();
    }
  }
}

// A smooth rig moving forward: cam_from_ref [1,S,4,4] for T frames × C cameras, time-major.
at::Tensor rig_poses(int64_t t, int64_t c) {
  std::vector<at::Tensor> poses;
  for (int64_t i = 0; i < t; ++i) {
    for (int64_t j = 0; j < c; ++j) {
      const auto r = geometry::rotation_from_axis_angle(at::tensor({0.0, 1.0, 0.0}, at::kDouble),
                                                        at::scalar_tensor(0.9 * j, at::kDouble));
      const auto ref_from_cam = geometry::make_transform(r, at::tensor({0.3 * j, 0.0, 2.0 * i}, at::kDouble));
      poses.push_back(geometry::invert_rigid(ref_from_cam));
    }
  }
  return at::stack(poses).unsqueeze(0).to(at::kFloat);
}

at::Tensor intrinsics(int64_t s, int64_t h, int64_t w) {
  auto k = at::zeros({1, s, 3, 3});
  k.select(-2, 0).select(-1, 0).fill_(0.8 * w);
  k.select(-2, 1).select(-1, 1).fill_(0.8 * w);
  k.select(-2, 0).select(-1, 2).fill_(w / 2.0);
  k.select(-2, 1).select(-1, 2).fill_(h / 2.0);
  k.select(-2, 2).select(-1, 2).fill_(1);
  return k;
}

}  // namespace

TEST(AttentionKinds, TemporalWithOneFrameEqualsFrameAttention) {
  auto block = small_block();
  const int64_t b = 2, c = 3, pp = 7;
  const auto x = randn({b * c, pp, 16}, 1);
  const auto pos = patch_positions(b * c, 2, 3, 1, c10::kCPU);
  const auto frame = run_block(*block, BlockKind::kFrame, x, pos, b, /*frames=*/1);
  const auto temporal = run_block(*block, BlockKind::kTemporal, x, pos, b, /*frames=*/1);
  EXPECT_LT((frame - temporal).abs().max().item<double>(), 1e-6);
}

TEST(AttentionKinds, GlobalWithOneViewEqualsFrameAttention) {
  auto block = small_block();
  const auto x = randn({2, 7, 16}, 2);
  const auto pos = patch_positions(2, 2, 3, 1, c10::kCPU);
  const auto frame = run_block(*block, BlockKind::kFrame, x, pos, /*batch=*/2, /*frames=*/1);
  const auto global = run_block(*block, BlockKind::kGlobal, x, pos, /*batch=*/2, /*frames=*/1);
  EXPECT_LT((frame - global).abs().max().item<double>(), 1e-6);
}

TEST(AttentionKinds, EachKindMixesExactlyTheViewsItShould) {
  auto block = small_block();
  const int64_t t = 3, c = 2, s = t * c;  // views s = t·C + c
  const auto x = randn({s, 7, 16}, 3);
  auto y = x.clone();
  y[2] += 3.0;  // perturb view (t=1, c=0)
  const auto pos = patch_positions(s, 2, 3, 1, c10::kCPU);
  auto run = [&](BlockKind k, const at::Tensor& in) { return run_block(*block, k, in, pos, 1, t); };
  EXPECT_EQ(changed_views(run(BlockKind::kFrame, x), run(BlockKind::kFrame, y)), (std::set<int64_t>{2}));
  // Temporal: only camera 0's stream (views 0, 2, 4), never camera 1.
  EXPECT_EQ(changed_views(run(BlockKind::kTemporal, x), run(BlockKind::kTemporal, y)), (std::set<int64_t>{0, 2, 4}));
  EXPECT_EQ(changed_views(run(BlockKind::kGlobal, x), run(BlockKind::kGlobal, y)).size(), static_cast<size_t>(s));
}

// The three attention kernels in each attention layout of the aggregator, in float64: outputs and the
// gradients of the tokens and of every block parameter agree to rounding.
TEST(AttentionKinds, SdpaChunkedAndMaterializedKernelsAgreeInDouble) {
  if (!compat::kHasScaledDotProductAttention) {
    GTEST_SKIP() << "LibTorch " << TORCH_VERSION << " has no scaled_dot_product_attention (needs >= 2.0)";
  }
  auto block = small_block();
  block->to(at::kDouble);
  const int64_t t = 3, c = 2, s = t * c;
  const auto x = randn({s, 7, 16}, 4).to(at::kDouble);
  const auto weights = randn({s, 7, 16}, 5).to(at::kDouble);
  const auto pos = patch_positions(s, 2, 3, 1, c10::kCPU);
  const int64_t saved = attention_chunk_bytes();
  set_attention_chunk_bytes(8 * 7 * 3);  // 3 query rows per chunk: several chunks and a remainder
  for (BlockKind kind : {BlockKind::kFrame, BlockKind::kTemporal, BlockKind::kGlobal}) {
    std::vector<std::vector<at::Tensor>> results;
    for (AttentionKernel kernel : {AttentionKernel::kMaterialized, AttentionKernel::kChunked, AttentionKernel::kSdpa}) {
      block->attn->set_kernel(kernel);
      const auto xin = x.clone().requires_grad_(true);
      const auto y = run_block(*block, kind, xin, pos, 1, t);
      std::vector<at::Tensor> inputs{xin};
      for (const auto& p : block->parameters()) inputs.push_back(p);
      auto grads = torch::autograd::grad({(y * weights).sum()}, inputs);
      grads.insert(grads.begin(), y.detach());
      results.push_back(grads);
    }
    for (size_t k = 1; k < results.size(); ++k) {
      for (size_t i = 0; i < results[0].size(); ++i) {
        const auto& ref = results[0][i];
        EXPECT_LT((results[k][i] - ref).abs().max().item<double>(), 1e-12 * std::max(1.0, ref.abs().max().item<double>()))
            << block_group_name(kind) << " kernel " << k << " tensor " << i << (i == 0 ? " (output)" : " (gradient)");
      }
    }
    EXPECT_GT(results[0][1].abs().max().item<double>(), 1e-3) << "the token gradient is trivially zero";
  }
  set_attention_chunk_bytes(saved);
  block->attn->set_kernel(AttentionKernel::kAuto);
}

// 6 cameras × 40 frames of global attention, forward and backward, through the kAuto kernel (SDPA on
// 2.x, chunked on 1.13): 240 views of 77 tokens are 18,480 tokens, whose score matrices (2 heads)
// would take 2.7 GB if materialised. Peak memory must stay far below that.
TEST(AttentionKinds, GlobalAttentionMemoryStaysBoundedAt6x40Views) {
  at::manual_seed(3);
  BlockOptions o;
  o.dim = 64;
  o.num_heads = 2;
  o.qk_norm = true;
  o.rope_frequency = 100;
  Block block(o);
  const int64_t t = 40, c = 6, s = t * c, hp = 6, wp = 12, p = hp * wp + 5;
  const auto x = randn({s, p, 64}, 6).requires_grad_(true);
  const auto pos = patch_positions(s, hp, wp, 5, c10::kCPU);
  const double materialised_mb = 2.0 * (s * p) * (s * p) * 4 / 1e6;
  test::reset_peak_rss();
  const double before_mb = test::peak_rss_mb();
  const auto y = run_block(*block, BlockKind::kGlobal, x, pos, 1, t);
  y.pow(2).sum().backward();
  const double growth_mb = test::peak_rss_mb() - before_mb;
  EXPECT_TRUE(x.grad().isfinite().all().item<bool>());
  EXPECT_LT(growth_mb, 600.0) << "peak memory grew by " << growth_mb << " MB; materialised scores need "
                              << materialised_mb << " MB";
  std::cout << "global attention 6x40 views (" << s * p << " tokens), " << attention_kernel_name(resolve_attention_kernel(AttentionKernel::kAuto))
            << ": peak memory +" << growth_mb << " MB (materialised scores: " << materialised_mb << " MB)\n";
}

TEST(Schedule, PresetsAndKeyNames) {
  const auto trig = build_schedule("trig", 24, {});
  EXPECT_EQ(trig[5], (std::vector<BlockKind>{BlockKind::kFrame, BlockKind::kTemporal}));
  EXPECT_EQ(trig[4], (std::vector<BlockKind>{BlockKind::kFrame, BlockKind::kTemporal, BlockKind::kRigFrame, BlockKind::kGlobal}));
  for (int64_t l : {0, 4, 11, 17, 23}) EXPECT_EQ(trig[l].size(), 4u) << l;
  EXPECT_EQ(build_schedule("rig3", 24, {})[4].size(), 2u);
  EXPECT_EQ(build_schedule("rig3", 24, {})[11].size(), 4u);
  EXPECT_EQ(build_schedule("vggt", 24, {})[7], (std::vector<BlockKind>{BlockKind::kFrame, BlockKind::kGlobal}));
  EXPECT_EQ(build_schedule("frame_only", 24, {})[0], (std::vector<BlockKind>{BlockKind::kFrame}));
  EXPECT_EQ(build_schedule("no_rig", 24, {})[0], (std::vector<BlockKind>{BlockKind::kFrame, BlockKind::kTemporal}));
  EXPECT_EQ(build_schedule("global_only", 24, {})[0], (std::vector<BlockKind>{BlockKind::kFrame, BlockKind::kRigFrame, BlockKind::kGlobal}));
  EXPECT_EQ(build_schedule("global_only", 24, {})[1], (std::vector<BlockKind>{BlockKind::kFrame}));
  EXPECT_THROW(build_schedule("sparse", 24, {}), Error);
  EXPECT_THROW(build_schedule("trig", 4, {0, 4}), c10::Error);

  TrigModel model(tiny_options());
  std::set<std::string> keys;
  for (const auto& [k, v] : state_dict(*model)) keys.insert(k);
  // tiny: 4 layers, rig at {0, 3}, decoupled prior with 1 + 4 + 2 injection sites.
  EXPECT_TRUE(keys.count("aggregator.temporal_blocks.2.attn.qkv.weight"));
  EXPECT_TRUE(keys.count("aggregator.global_blocks.3.attn.qkv.weight"));
  EXPECT_FALSE(keys.count("aggregator.global_blocks.2.attn.qkv.weight"));
  EXPECT_TRUE(keys.count("aggregator.rig_frame_blocks.0.norm1.weight"));
  EXPECT_FALSE(keys.count("aggregator.rig_frame_blocks.1.norm1.weight"));
  EXPECT_TRUE(keys.count("aggregator.traj_encoder.weight"));
  EXPECT_TRUE(keys.count("aggregator.rig_encoder.weight"));
  EXPECT_TRUE(keys.count("aggregator.camera_adapters.6.weight"));
  EXPECT_FALSE(keys.count("aggregator.camera_adapters.7.weight"));
  EXPECT_EQ(model->aggregator->num_injection_sites(), 7);
}

TEST(PosePrior, ZeroAdaptersChangeNothingAtInitAndGradientsReachThem) {
  auto o = tiny_options();
  TrigModel model(o);
  model->eval();
  const int64_t t = 2, c = 3, s = t * c, h = 28, w = 56;
  const auto images = at::rand({1, s, 3, h, w});
  const PriorInputs prior{rig_poses(t, c), intrinsics(s, h, w)};
  at::Tensor with_depth, without_depth;
  {
    at::NoGradGuard g;
    const auto with = model->forward(images, t, prior);
    const auto without = model->forward(images, t, std::nullopt);
    EXPECT_TRUE(at::equal(with.depth, without.depth));
    EXPECT_TRUE(at::equal(with.pose_enc, without.pose_enc));
    EXPECT_TRUE(with.metric);
    EXPECT_FALSE(without.metric);
    // The clip scale: mean distance of the other 5 camera centres from the reference.
    const auto centres = geometry::camera_centers(prior.cam_from_ref[0].to(at::kDouble)).narrow(0, 1, s - 1);
    EXPECT_NEAR(with.scale.item<double>(), centres.norm(2, -1).mean().item<double>(), 1e-5);
    EXPECT_TRUE(at::allclose(with.metric_depth(), with.depth * with.scale.item<double>()));
  }
  model->train();
  const auto out = model->forward(images, t, prior);
  (out.depth.mean() + out.pose_enc.sum()).backward();
  for (int64_t k = 0; k < model->aggregator->num_injection_sites(); ++k) {
    const auto& g = model->aggregator->camera_adapters[k]->as<torch::nn::LinearImpl>()->weight.grad();
    ASSERT_TRUE(g.defined()) << "adapter " << k;
    EXPECT_GT(g.abs().sum().item<double>(), 0.0) << "adapter " << k;
  }
  // Zero adapters block the gradient to the encoders at step 0 (it flows once adapters move).
  for (const auto& p : model->aggregator->patch_embed->parameters()) EXPECT_FALSE(p.requires_grad());
}

TEST(Training, CheckpointedActivationsGiveTheSameGradients) {
  // The same tiny model (same seed) with and without activation checkpointing: identical loss and
  // gradients for every parameter, since the recomputation repeats the same operations.
  auto o = tiny_options();
  o.backbone.frozen = false;
  o.dpt.frames_chunk_size = 4;  // two chunks of the 6 views: each chunk is checkpointed apart
  at::manual_seed(11);
  TrigModel plain(o);
  o.checkpoint_activations = true;
  at::manual_seed(11);
  TrigModel recomputed(o);
  const int64_t t = 2, c = 3, s = t * c, h = 28, w = 56;
  const auto images = at::rand({1, s, 3, h, w});
  const PriorInputs prior{rig_poses(t, c), intrinsics(s, h, w)};
  std::vector<double> losses;
  for (auto* m : {&plain, &recomputed}) {
    (*m)->train();
    const auto out = (*m)->forward(images, t, prior);
    const auto loss = out.depth.mean() + out.world_points.pow(2).mean() + out.depth_conf.mean() + out.pose_enc_list[0].sum() +
                      out.pose_enc.pow(2).sum();
    loss.backward();
    losses.push_back(loss.item<double>());
  }
  EXPECT_EQ(losses[0], losses[1]);
  const auto a = plain->named_parameters(), b = recomputed->named_parameters();
  int64_t with_grad = 0;
  for (const auto& item : a) {
    const auto& ga = item.value().grad();
    const auto& gb = b[item.key()].grad();
    ASSERT_EQ(ga.defined(), gb.defined()) << item.key();
    if (!ga.defined()) continue;
    ++with_grad;
    const double scale = std::max(1e-12, ga.abs().max().item<double>());
    EXPECT_LE((ga - gb).abs().max().item<double>() / scale, 1e-5) << item.key();
  }
  EXPECT_GT(with_grad, 300);
}

TEST(PosePrior, DroppedPriorEqualsTheNonePath) {
  auto o = tiny_options();
  o.prior.dropout = 1.0;  // always drop while training
  TrigModel model(o);
  const int64_t t = 2, c = 2, s = t * c, h = 28, w = 28;
  // Non-zero adapters so that the prior would matter if it were used.
  {
    at::NoGradGuard g;
    for (auto& p : model->aggregator->camera_adapters->parameters()) p.normal_(0, 0.1);
  }
  const auto images = at::rand({1, s, 3, h, w});
  const PriorInputs prior{rig_poses(t, c), intrinsics(s, h, w)};
  at::NoGradGuard g;
  model->train();  // no dropout layers exist, so train mode differs only in prior dropout
  const auto dropped = model->forward(images, t, prior);
  model->eval();
  const auto none = model->forward(images, t, std::nullopt);
  const auto used = model->forward(images, t, prior);
  EXPECT_TRUE(at::allclose(dropped.depth, none.depth, 1e-6, 1e-7));
  EXPECT_TRUE(at::allclose(dropped.pose_enc, none.pose_enc, 1e-6, 1e-7));
  EXPECT_GT((used.pose_enc - none.pose_enc).abs().max().item<double>(), 1e-4);
  EXPECT_DOUBLE_EQ(dropped.scale.item<double>(), 1.0);
}

TEST(PosePrior, EntangledVariantHasOmniVggtKeys) {
  auto o = tiny_options();
  o.prior.type = "entangled";
  o.schedule = "vggt";
  TrigModel model(o);
  std::set<std::string> keys;
  for (const auto& [k, v] : state_dict(*model)) keys.insert(k);
  // VGGT mode: 4 frame blocks -> 1 + 4 = 5 sites, as OmniVGGT's 25 for 24 layers.
  EXPECT_TRUE(keys.count("aggregator.pose_embeddings.4.weight"));
  EXPECT_FALSE(keys.count("aggregator.pose_embeddings.5.weight"));
  EXPECT_TRUE(keys.count("aggregator.camera_adapters.4.bias"));
  EXPECT_FALSE(keys.count("aggregator.traj_encoder.weight"));
  const auto images = at::rand({1, 2, 3, 28, 28});
  at::NoGradGuard g;
  model->eval();
  const PriorInputs prior{rig_poses(1, 2), intrinsics(2, 28, 28)};
  EXPECT_TRUE(at::equal(model->forward(images, 1, prior).depth, model->forward(images, 1, std::nullopt).depth));
}

TEST(Weights, StrictLoadReportsEveryProblemAtOnce) {
  TrigModel model(tiny_options());
  auto sd = state_dict(*model);
  NamedTensors broken;
  for (auto& [k, v] : sd) {
    if (k == "aggregator.camera_token") continue;                                  // missing
    if (k == "camera_head.embed_pose.weight") broken.emplace_back(k, at::zeros({3, 3}));  // mis-shaped
    else broken.emplace_back(k, v.clone());
  }
  broken.emplace_back("aggregator.unknown", at::zeros({1}));  // unexpected
  try {
    load_state_dict(*model, broken, "w.safetensors");
    FAIL() << "strict load accepted broken weights";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("w.safetensors"), std::string::npos) << m;
    EXPECT_NE(m.find("1 missing [aggregator.camera_token]"), std::string::npos) << m;
    EXPECT_NE(m.find("1 unexpected [aggregator.unknown]"), std::string::npos) << m;
    EXPECT_NE(m.find("camera_head.embed_pose.weight"), std::string::npos) << m;
  }
  // A clean round trip through safetensors restores every value.
  test::ScratchDir dir;
  save_weights(dir / "tiny.safetensors", *model);
  TrigModel other(tiny_options());
  load_state_dict(*other, read_weights(dir / "tiny.safetensors"), "tiny.safetensors");
  const auto a = state_dict(*model), b = state_dict(*other);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(at::equal(a[i].second, b[i].second)) << a[i].first;
}

TEST(Weights, VggtImportFillsTemporalAndRigBlocks) {
  auto vggt_opts = tiny_options();
  vggt_opts.schedule = "vggt";
  vggt_opts.prior.type = "none";
  TrigModel vggt(vggt_opts);
  auto source = state_dict(*vggt);
  source.emplace_back("track_head.fnet.weight", at::zeros({2}));
  TrigModel trig_model(tiny_options());
  const auto report = import_checkpoint(*trig_model, source, CheckpointKind::kVggt, "vggt.safetensors");
  EXPECT_EQ(report.ignored, (std::vector<std::string>{"track_head.fnet.weight"}));
  EXPECT_FALSE(report.initialised.empty());
  const auto get = [](TrigModel& m, const std::string& key) {
    for (const auto& [k, v] : state_dict(*m)) {
      if (k == key) return v;
    }
    return at::Tensor();
  };
  EXPECT_TRUE(at::equal(get(trig_model, "aggregator.temporal_blocks.2.attn.qkv.weight"),
                        get(vggt, "aggregator.global_blocks.2.attn.qkv.weight")));
  EXPECT_TRUE(at::equal(get(trig_model, "aggregator.rig_frame_blocks.3.mlp.fc1.weight"),
                        get(vggt, "aggregator.frame_blocks.3.mlp.fc1.weight")));
  EXPECT_TRUE(at::equal(get(trig_model, "aggregator.global_blocks.3.ls1.gamma"), get(vggt, "aggregator.global_blocks.3.ls1.gamma")));
  EXPECT_TRUE(at::equal(get(trig_model, "aggregator.camera_adapters.0.weight"), at::zeros({64, 64})));
  // A stray key is refused.
  source.emplace_back("aggregator.something_else", at::zeros({1}));
  EXPECT_THROW(import_checkpoint(*trig_model, source, CheckpointKind::kVggt, "vggt.safetensors"), Error);
}

TEST(Weights, OmniVggtImportFillsTheEntangledPrior) {
  auto o = tiny_options();
  o.schedule = "vggt";
  o.prior.type = "entangled";
  TrigModel omni(o);
  {
    at::NoGradGuard g;
    for (auto& p : omni->aggregator->camera_adapters->parameters()) p.normal_();
  }
  auto source = state_dict(*omni);
  source.emplace_back("aggregator.depth_placeholder", at::zeros({1, 1, 64}));
  source.emplace_back("aggregator.depth_patch_embed.proj.weight", at::zeros({64, 2, 14, 14}));
  TrigModel target(o);
  const auto report = import_checkpoint(*target, source, CheckpointKind::kOmniVggt, "omnivggt.pt");
  EXPECT_TRUE(report.initialised.empty());
  EXPECT_EQ(report.ignored.size(), 2u);
  const auto a = state_dict(*omni), b = state_dict(*target);
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(at::equal(a[i].second, b[i].second)) << a[i].first;
}

}  // namespace trig::model
