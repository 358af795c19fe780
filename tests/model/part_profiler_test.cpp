#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "tests/support/shared_data.h"
#include "trig/core/config.h"
#include "trig/model/layers.h"
#include "trig/core/profiling.h"
#include "trig/model/trig_model.h"

namespace trig::model {
namespace {

double flops_of(const std::map<std::string, PartStats>& parts, const std::string& name) {
  const auto it = parts.find(name);
  return it == parts.end() ? -1.0 : it->second.flops;
}

}  // namespace

TEST(PartProfiler, CountsMatrixProductsAndConvolutionsFromTheirShapes) {
  const auto x = at::randn({3, 5, 16}), w = at::randn({32, 16}), bias = at::randn({32});
  const auto image = at::randn({2, 8, 9, 11}), kernel = at::randn({4, 8, 3, 3});
  const auto coarse = at::randn({2, 8, 5, 6}), up_kernel = at::randn({8, 4, 4, 4});
  PartProfiler profiler(/*count_flops=*/true);
  {
    TRIG_PART("linear");
    (void)at::linear(x, w, bias);  // 15 rows × 16 × 32
  }
  {
    TRIG_PART("conv");
    // 3×3, stride 2, padding 1: 9×11 -> 5×6 outputs of 4 channels, each 8·9 products.
    (void)at::conv2d(image, kernel, {}, 2, 1);
  }
  {
    TRIG_PART("up");
    // Transposed 4×4, stride 4: every one of the 5·6 input pixels scatters 8·4·16 products.
    (void)at::conv_transpose2d(coarse, up_kernel, {}, 4);
  }
  const auto parts = profiler.parts();
  EXPECT_DOUBLE_EQ(flops_of(parts, "linear"), 2.0 * 15 * 16 * 32);
  EXPECT_DOUBLE_EQ(flops_of(parts, "conv"), 2.0 * 2 * 4 * 8 * 9 * 5 * 6);
  EXPECT_DOUBLE_EQ(flops_of(parts, "up"), 2.0 * 2 * 8 * 4 * 16 * 5 * 6);
  EXPECT_EQ(parts.at("conv").calls, 1);
  // The time inside the counted calls is part of the part's time.
  for (const char* name : {"linear", "conv", "up"}) {
    EXPECT_GT(parts.at(name).kernel_seconds, 0.0) << name;
    EXPECT_LE(parts.at(name).kernel_seconds, parts.at(name).seconds) << name;
  }
}

TEST(PartProfiler, CountsAttentionOnceWhateverTheKernelAndTheBackwardPerGradient) {
  const auto q = at::randn({1, 2, 7, 8}), k = at::randn({1, 2, 9, 8}), v = at::randn({1, 2, 9, 8});
  const double attention = 2.0 * 2 * 7 * 9 * (8 + 8);  // Q·Kᵀ and P·V for 2 heads
  for (auto kernel : {AttentionKernel::kAuto, AttentionKernel::kChunked, AttentionKernel::kMaterialized}) {
    PartProfiler profiler(true);
    {
      TRIG_PART("attention");
      (void)softmax_attention(q, k, v, kernel);
    }
    EXPECT_DOUBLE_EQ(flops_of(profiler.parts(), "attention"), attention) << attention_kernel_name(kernel);
  }
  // Backward of a convolution whose input and weight both need gradients: the forward count twice.
  const auto image = at::randn({2, 8, 9, 11}).requires_grad_(), kernel = at::randn({4, 8, 3, 3}).requires_grad_();
  const auto y = at::conv2d(image, kernel, {}, 2, 1).sum();
  PartProfiler profiler(true);
  {
    TRIG_PART("backward");
    y.backward();
  }
  EXPECT_DOUBLE_EQ(flops_of(profiler.parts(), "backward"), 2 * 2.0 * 2 * 4 * 8 * 9 * 5 * 6);
}

TEST(PartProfiler, NestedPartsHaveTheirOwnPathAndTime) {
  const auto a = at::randn({64, 64});
  PartProfiler profiler(true);
  {
    TRIG_PART("outer");
    (void)at::mm(a, a);
    {
      TRIG_PART("inner");
      (void)at::mm(a, a);
      (void)at::mm(a, a);
    }
  }
  (void)at::mm(a, a);  // outside every part
  const auto parts = profiler.parts();
  const double one = 2.0 * 64 * 64 * 64;
  EXPECT_DOUBLE_EQ(flops_of(parts, "outer"), one);
  EXPECT_DOUBLE_EQ(flops_of(parts, "outer/inner"), 2 * one);
  EXPECT_DOUBLE_EQ(flops_of(parts, ""), one);
  EXPECT_EQ(parts.at("outer/inner").calls, 1);
  EXPECT_GT(parts.at("outer/inner").seconds, 0.0);
  EXPECT_GE(parts.at("outer").seconds, 0.0);
  EXPECT_THROW(PartProfiler second(false), c10::Error);  // one at a time
}

// The backward is split by the part whose forward made each autograd node: "backward/first" holds
// the gradients of the product made in "first" (two products of the forward's count: dA and dB), the
// loss made outside every part stays in "backward", and the nodes are listed under their part.
TEST(PartProfiler, TheBackwardIsBookedToThePartsWhoseForwardMadeIt) {
  const auto a = at::randn({32, 48}).requires_grad_(), b = at::randn({48, 16}).requires_grad_();
  const auto c = at::randn({16, 8}).requires_grad_();
  for (bool count : {true, false}) {
    PartProfiler profiler(count);
    at::Tensor y, z;
    {
      TRIG_PART("first");
      y = at::mm(a, b);
    }
    {
      TRIG_PART("second");
      z = at::mm(y, c);
    }
    const auto loss = z.sum();
    {
      TRIG_PART("backward");
      loss.backward();
    }
    const auto parts = profiler.parts();
    ASSERT_TRUE(parts.count("backward/first") && parts.count("backward/second")) << "count_flops " << count;
    EXPECT_GT(parts.at("backward/first").seconds, 0.0);
    EXPECT_EQ(parts.at("backward/second").calls, 1);  // one MmBackward0 node
    if (!count) continue;
    EXPECT_DOUBLE_EQ(flops_of(parts, "backward/first"), 2 * 2.0 * 32 * 48 * 16);
    EXPECT_DOUBLE_EQ(flops_of(parts, "backward/second"), 2 * 2.0 * 32 * 16 * 8);
    EXPECT_DOUBLE_EQ(flops_of(parts, "backward"), 0.0);  // SumBackward0, AccumulateGrad
    EXPECT_EQ(parts.count("backward/backward"), 0u);
    const auto ops = profiler.ops();
    EXPECT_EQ(ops.count("backward/second:MmBackward0"), 1u);
    EXPECT_EQ(ops.count("backward:SumBackward0"), 1u);
    a.mutable_grad().reset();
    b.mutable_grad().reset();
    c.mutable_grad().reset();
  }
}

TEST(PartProfiler, TheModelsPartsAndTheDinoCountFromItsShapes) {
  const auto cfg = Config::load((test::source_dir() / "configs/model/tiny.yaml").string());
  auto o = read_options<ModelOptions>(cfg, "model");
  o.img_size = 56;
  TrigModel model(o);
  model->eval();
  const at::NoGradGuard no_grad;
  const int64_t s = 4, h = 28, w = 42;  // 2×3 patches
  const auto images = at::rand({1, s, 3, h, w});
  PartProfiler profiler(true);
  (void)model->forward(images, 2);
  const auto parts = profiler.parts();
  for (const char* name : {"dino", "aggregator", "camera_head", "depth_head", "point_head"}) {
    ASSERT_TRUE(parts.count(name)) << name;
    EXPECT_GT(parts.at(name).flops, 0.0) << name;
  }
  // DINO per view: the 14×14 patch convolution, then per block 24·N·D² (qkv, proj, the 4× MLP) and
  // 4·N²·D (attention), N = 1 + registers + patches.
  const double d = static_cast<double>(o.embed_dim), patches = 6, n = 1 + o.backbone.num_register_tokens + patches;
  const double per_view = 2 * patches * 3 * 14 * 14 * d + o.backbone.depth * (24 * n * d * d + 4 * n * n * d);
  ASSERT_EQ(o.backbone.mlp_ratio, 4.0);
  EXPECT_DOUBLE_EQ(parts.at("dino").flops, s * per_view);
}

TEST(PartProfiler, PeakResidentMemoryIsPerPart) {
  if (!PartProfiler::tracks_peak_rss()) GTEST_SKIP() << "this kernel cannot reset the resident high-water mark";
  constexpr int64_t kMb = 1 << 20;
  PartProfiler profiler(/*count_flops=*/false);
  {
    TRIG_PART("big");
    {
      TRIG_PART("inner");
      at::Tensor a = at::empty({256 * kMb}, at::kByte);
      a.fill_(1);  // 256 MB resident inside "big/inner", freed at the end of the scope
    }
  }
  {
    TRIG_PART("small");
    at::Tensor b = at::empty({16 * kMb}, at::kByte);
    b.fill_(1);
  }
  const auto parts = profiler.parts();
  const double big = parts.at("big").peak_rss_mb, inner = parts.at("big/inner").peak_rss_mb;
  const double small = parts.at("small").peak_rss_mb;
  EXPECT_GE(inner, 256.0);
  EXPECT_GE(big, inner);  // a nested part's peak is also its parent's
  // The 256 MB were returned before "small" began; its peak is its own 16 MB on top of the rest.
  EXPECT_LT(small, inner - 200.0) << "big " << big << " inner " << inner << " small " << small;
  EXPECT_GT(small, 16.0);
}

}  // namespace trig::model
