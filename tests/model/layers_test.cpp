#include <ATen/ATen.h>
#include <torch/csrc/autograd/autograd.h>
#include <gtest/gtest.h>

#include <cmath>

#include "trig/model/layers.h"

namespace trig::model {
namespace {
at::Tensor randn(at::IntArrayRef shape, uint64_t seed) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  return at::randn(shape, gen, at::kFloat);
}
}  // namespace

TEST(Attention, ChunkedEqualsMaterialized) {
  const auto q = randn({2, 3, 301, 16}, 1), k = randn({2, 3, 301, 16}, 2), v = randn({2, 3, 301, 16}, 3);
  const auto ref = softmax_attention(q, k, v, AttentionKernel::kMaterialized);
  const int64_t saved = attention_chunk_bytes();
  // A budget of 8 query rows per chunk: 37 full chunks and a remainder of 5.
  set_attention_chunk_bytes(2 * 3 * 301 * 4 * 8);
  const auto chunked = softmax_attention(q, k, v, AttentionKernel::kChunked);
  set_attention_chunk_bytes(saved);
  EXPECT_LT((chunked - ref).abs().max().item<double>(), 1e-5);
  EXPECT_LT((softmax_attention(q, k, v, AttentionKernel::kAuto) - ref).abs().max().item<double>(), 1e-5);
  // Against the formula on one row, in double.
  const auto qd = q.to(at::kDouble), kd = k.to(at::kDouble), vd = v.to(at::kDouble);
  const auto w = at::softmax(at::matmul(qd[1][2][5], kd[1][2].t()) / 4.0, -1);
  EXPECT_LT((at::matmul(w, vd[1][2]) - chunked[1][2][5].to(at::kDouble)).abs().max().item<double>(), 1e-5);
}

TEST(Attention, ChunkedBackwardEqualsAutogradOfTheMaterializedKernel) {
  // Double precision so that the comparison tests the algebra, not rounding.
  auto make = [](uint64_t seed) { return randn({2, 2, 37, 8}, seed).to(at::kDouble).requires_grad_(true); };
  const auto q = make(11), k = make(12), v = make(13);
  const auto weights = randn({2, 2, 37, 8}, 14).to(at::kDouble);
  const int64_t saved = attention_chunk_bytes();
  set_attention_chunk_bytes(2 * 2 * 2 * 37 * 8 * 5);  // 5 rows per chunk in the backward: 7 chunks + 2
  const auto chunked = softmax_attention(q, k, v, AttentionKernel::kChunked);
  const auto grads = torch::autograd::grad({(chunked * weights).sum()}, {q, k, v});
  set_attention_chunk_bytes(saved);
  const auto ref = softmax_attention(q, k, v, AttentionKernel::kMaterialized);
  const auto ref_grads = torch::autograd::grad({(ref * weights).sum()}, {q, k, v});
  EXPECT_LT((chunked - ref).abs().max().item<double>(), 1e-12);
  for (int i = 0; i < 3; ++i) {
    EXPECT_LT((grads[i] - ref_grads[i]).abs().max().item<double>(), 1e-12) << "gradient " << i;
    EXPECT_GT(ref_grads[i].abs().max().item<double>(), 1e-3) << "gradient " << i << " is trivially zero";
  }
}

TEST(Attention, KeysAndValuesOfDifferentLength) {
  const auto q = randn({1, 2, 5, 8}, 4), k = randn({1, 2, 9, 8}, 5), v = randn({1, 2, 9, 8}, 6);
  const auto a = softmax_attention(q, k, v, AttentionKernel::kChunked);
  ASSERT_EQ(a.sizes(), (at::IntArrayRef{1, 2, 5, 8}));
  EXPECT_LT((a - softmax_attention(q, k, v, AttentionKernel::kMaterialized)).abs().max().item<double>(), 1e-6);
}

TEST(Rope, HandComputedRotation) {
  // head dim 8: channels [0,4) rotate by y, [4,8) by x; within a half of 4: (a0,a1,b0,b1) with
  // θ_i = p·100^(−2i/4), i.e. inverse frequencies (1, 0.1).
  auto x = at::arange(1, 9, at::kFloat).view({1, 1, 1, 8});
  const auto pos = at::tensor({3, 7}, at::kLong).view({1, 1, 2});
  const auto out = rope_2d(x, pos, 100.0).view({8});
  auto expect_half = [&](int offset, double p) {
    const double a0 = offset + 1, a1 = offset + 2, b0 = offset + 3, b1 = offset + 4;
    const double t0 = p * 1.0, t1 = p * 0.1;
    EXPECT_NEAR(out[offset + 0].item<double>(), a0 * std::cos(t0) - b0 * std::sin(t0), 1e-5);
    EXPECT_NEAR(out[offset + 1].item<double>(), a1 * std::cos(t1) - b1 * std::sin(t1), 1e-5);
    EXPECT_NEAR(out[offset + 2].item<double>(), b0 * std::cos(t0) + a0 * std::sin(t0), 1e-5);
    EXPECT_NEAR(out[offset + 3].item<double>(), b1 * std::cos(t1) + a1 * std::sin(t1), 1e-5);
  };
  expect_half(0, 3.0);  // y
  expect_half(4, 7.0);  // x
  // Position (0,0) is the identity.
  EXPECT_TRUE(at::allclose(rope_2d(x, at::zeros({1, 1, 2}, at::kLong), 100.0), x));
}

TEST(Rope, DotProductDependsOnlyOnRelativePosition) {
  const auto q = randn({1, 1, 1, 64}, 7), k = randn({1, 1, 1, 64}, 8);
  auto dot = [&](int64_t qy, int64_t qx, int64_t ky, int64_t kx) {
    const auto rq = rope_2d(q, at::tensor({qy, qx}, at::kLong).view({1, 1, 2}), 100.0);
    const auto rk = rope_2d(k, at::tensor({ky, kx}, at::kLong).view({1, 1, 2}), 100.0);
    return (rq * rk).sum().item<double>();
  };
  EXPECT_NEAR(dot(2, 5, 1, 1), dot(12, 9, 11, 5), 1e-4);
  EXPECT_GT(std::abs(dot(2, 5, 1, 1) - dot(2, 5, 1, 2)), 1e-4);
}

TEST(Rope, PatchPositionsFollowVggt) {
  const auto pos = patch_positions(2, 2, 3, 5, c10::kCPU);
  ASSERT_EQ(pos.sizes(), (at::IntArrayRef{2, 11, 2}));
  EXPECT_TRUE(pos.narrow(1, 0, 5).eq(0).all().item<bool>());  // special tokens at (0,0)
  // Patch 4 of a 2×3 grid is row 1, col 1 -> (2, 2); patch 2 is row 0, col 2 -> (1, 3).
  EXPECT_EQ(pos[1][5 + 4][0].item<int64_t>(), 2);
  EXPECT_EQ(pos[1][5 + 4][1].item<int64_t>(), 2);
  EXPECT_EQ(pos[0][5 + 2][0].item<int64_t>(), 1);
  EXPECT_EQ(pos[0][5 + 2][1].item<int64_t>(), 3);
}

TEST(Block, KeysMatchVggtAndResidualsComposeAsDesigned) {
  BlockOptions o;
  o.dim = 32;
  o.num_heads = 2;
  o.qk_norm = true;
  o.rope_frequency = 100;
  Block block(o);
  std::vector<std::string> keys;
  for (const auto& p : block->named_parameters()) keys.push_back(p.key());
  const std::vector<std::string> expected = {
      "norm1.weight", "norm1.bias", "attn.qkv.weight", "attn.qkv.bias", "attn.q_norm.weight", "attn.q_norm.bias",
      "attn.k_norm.weight", "attn.k_norm.bias", "attn.proj.weight", "attn.proj.bias", "ls1.gamma",
      "norm2.weight", "norm2.bias", "mlp.fc1.weight", "mlp.fc1.bias", "mlp.fc2.weight", "mlp.fc2.bias", "ls2.gamma"};
  EXPECT_EQ(keys, expected);
  EXPECT_TRUE(at::allclose(block->ls1->gamma, at::full({32}, 0.01f)));
  // With zero LayerScale the block is the identity.
  at::NoGradGuard g;
  block->ls1->gamma.zero_();
  block->ls2->gamma.zero_();
  const auto x = randn({2, 5, 32}, 9);
  EXPECT_TRUE(at::equal(block->forward(x, patch_positions(2, 1, 4, 1, c10::kCPU)), x));
}

}  // namespace trig::model
