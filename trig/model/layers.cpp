#include "trig/model/layers.h"

#include <ATen/ATen.h>

#include <atomic>
#include <cmath>

#include "trig/core/compat.h"

namespace trig::model {
namespace {

std::atomic<int64_t> g_chunk_bytes{int64_t{64} << 20};

at::Tensor materialized_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v) {
  const double scale = 1.0 / std::sqrt(static_cast<double>(q.size(-1)));
  return at::matmul(at::softmax(at::matmul(q * scale, k.transpose(-2, -1)), -1), v);
}

// Exact attention with bounded memory: for each chunk of queries, scores = (q·scale)·kᵀ into one
// reused buffer, softmax in place, then scores·v written straight into the output rows.
at::Tensor chunked_attention(const at::Tensor& q_in, const at::Tensor& k_in, const at::Tensor& v_in) {
  const int64_t b = q_in.size(0), h = q_in.size(1), nq = q_in.size(2), d = q_in.size(3);
  const int64_t nk = k_in.size(2);
  const double scale = 1.0 / std::sqrt(static_cast<double>(d));
  // Fold the scale into q once (N·D multiplies instead of N·N).
  const auto q = (q_in * scale).reshape({b * h, nq, d});
  const auto kt = k_in.reshape({b * h, nk, d}).transpose(1, 2);
  const auto v = v_in.reshape({b * h, nk, d});
  const int64_t row_bytes = b * h * nk * static_cast<int64_t>(q.element_size());
  const int64_t chunk = std::max<int64_t>(1, std::min<int64_t>(nq, g_chunk_bytes.load() / std::max<int64_t>(1, row_bytes)));
  if (at::GradMode::is_enabled() && (q.requires_grad() || kt.requires_grad() || v.requires_grad())) {
    // Training: the same chunks through differentiable ops (autograd keeps each chunk's softmax).
    std::vector<at::Tensor> parts;
    for (int64_t start = 0; start < nq; start += chunk) {
      const int64_t len = std::min(chunk, nq - start);
      parts.push_back(at::bmm(at::softmax(at::bmm(q.narrow(1, start, len), kt), -1), v));
    }
    return at::cat(parts, 1).view({b, h, nq, d});
  }
  auto out = at::empty({b * h, nq, d}, q.options());
  if (chunk >= nq) {
    auto scores = at::bmm(q, kt);
    at::_softmax_out(scores, scores, -1, false);
    at::bmm_out(out, scores, v);
    return out.view({b, h, nq, d});
  }
  auto buffer = at::empty({b * h, chunk, nk}, q.options());
  auto out_chunk = at::empty({b * h, chunk, d}, q.options());
  for (int64_t start = 0; start < nq; start += chunk) {
    const int64_t len = std::min(chunk, nq - start);
    // The last, shorter chunk gets its own contiguous buffers (a narrowed view of the full buffer is
    // not contiguous, and the in-place softmax must not go through a copy).
    auto scores = len == chunk ? buffer : at::empty({b * h, len, nk}, q.options());
    auto o = len == chunk ? out_chunk : at::empty({b * h, len, d}, q.options());
    at::bmm_out(scores, q.narrow(1, start, len), kt);
    at::_softmax_out(scores, scores, -1, false);
    at::bmm_out(o, scores, v);
    out.narrow(1, start, len).copy_(o);
  }
  return out.view({b, h, nq, d});
}

at::Tensor rotate_half(const at::Tensor& x) {
  const int64_t half = x.size(-1) / 2;
  return at::cat({-x.narrow(-1, half, half), x.narrow(-1, 0, half)}, -1);
}

// One axis of the 2-D RoPE: t [B, H, N, d], p [B, N].
at::Tensor rope_1d(const at::Tensor& t, const at::Tensor& p, double frequency) {
  const int64_t d = t.size(-1);
  // As VGGT: inverse frequencies and angles in fp32, then cast to the token dtype before cos/sin.
  const auto inv_freq =
      1.0 / at::pow(frequency, at::arange(0, d, 2, t.options().dtype(at::kFloat)) / static_cast<double>(d));
  auto angles = p.to(at::kFloat).unsqueeze(-1) * inv_freq;  // [B, N, d/2]
  angles = at::cat({angles, angles}, -1).to(t.scalar_type()).unsqueeze(1);
  return t * angles.cos() + rotate_half(t) * angles.sin();
}

}  // namespace

void set_attention_chunk_bytes(int64_t bytes) { g_chunk_bytes = std::max<int64_t>(bytes, 1); }
int64_t attention_chunk_bytes() { return g_chunk_bytes.load(); }

at::Tensor softmax_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, AttentionKernel kernel) {
  TORCH_CHECK(q.dim() == 4 && k.dim() == 4 && v.dim() == 4, "softmax_attention: expected [B,H,N,D] tensors, got ",
              q.sizes(), ", ", k.sizes(), ", ", v.sizes());
  switch (kernel) {
    case AttentionKernel::kMaterialized:
      return materialized_attention(q, k, v);
    case AttentionKernel::kChunked:
      return chunked_attention(q, k, v);
    case AttentionKernel::kAuto:
    default:
      if constexpr (compat::kHasScaledDotProductAttention) return compat::scaled_dot_product_attention(q, k, v);
      return chunked_attention(q, k, v);
  }
}

at::Tensor rope_2d(const at::Tensor& x, const at::Tensor& positions, double frequency) {
  TORCH_CHECK(x.size(-1) % 4 == 0, "rope_2d: head dim must be a multiple of 4, got ", x.size(-1));
  TORCH_CHECK(positions.dim() == 3 && positions.size(-1) == 2 && positions.size(1) == x.size(2),
              "rope_2d: positions must be [B, N, 2] matching x ", x.sizes(), ", got ", positions.sizes());
  const int64_t half = x.size(-1) / 2;
  const auto y = rope_1d(x.narrow(-1, 0, half), positions.select(-1, 0), frequency);
  const auto xx = rope_1d(x.narrow(-1, half, half), positions.select(-1, 1), frequency);
  return at::cat({y, xx}, -1);
}

at::Tensor patch_positions(int64_t batch, int64_t hp, int64_t wp, int64_t num_special, c10::Device device) {
  const auto opts = at::TensorOptions().dtype(at::kLong).device(device);
  const auto rows = at::arange(hp, opts).repeat_interleave(wp) + 1;
  const auto cols = at::arange(wp, opts).repeat({hp}) + 1;
  const auto patches = at::stack({rows, cols}, -1);
  const auto special = at::zeros({num_special, 2}, opts);
  return at::cat({special, patches}, 0).unsqueeze(0).expand({batch, num_special + hp * wp, 2});
}

AttentionImpl::AttentionImpl(const AttentionOptions& options) : options_(options) {
  TORCH_CHECK(options.dim % options.num_heads == 0, "Attention: dim ", options.dim, " is not divisible by ",
              options.num_heads, " heads");
  qkv = register_module("qkv", torch::nn::Linear(torch::nn::LinearOptions(options.dim, 3 * options.dim).bias(options.qkv_bias)));
  const int64_t head_dim = options.dim / options.num_heads;
  if (options.qk_norm) {
    q_norm = register_module("q_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({head_dim}).eps(1e-5)));
    k_norm = register_module("k_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({head_dim}).eps(1e-5)));
  }
  proj = register_module("proj", torch::nn::Linear(torch::nn::LinearOptions(options.dim, options.dim).bias(options.proj_bias)));
}

at::Tensor AttentionImpl::forward(const at::Tensor& x, const at::Tensor& positions) {
  const int64_t b = x.size(0), n = x.size(1), c = x.size(2);
  const int64_t heads = options_.num_heads;
  const auto qkv_out = qkv->forward(x).reshape({b, n, 3, heads, c / heads}).permute({2, 0, 3, 1, 4});
  auto q = qkv_out[0], k = qkv_out[1];
  const auto v = qkv_out[2];
  if (options_.qk_norm) {
    q = q_norm->forward(q);
    k = k_norm->forward(k);
  }
  if (options_.rope_frequency > 0 && positions.defined()) {
    q = rope_2d(q, positions, options_.rope_frequency);
    k = rope_2d(k, positions, options_.rope_frequency);
  }
  const auto out = softmax_attention(q.contiguous(), k.contiguous(), v.contiguous(), options_.kernel);
  return proj->forward(out.transpose(1, 2).reshape({b, n, c}));
}

MlpImpl::MlpImpl(int64_t in_features, int64_t hidden_features, int64_t out_features, bool bias) {
  fc1 = register_module("fc1", torch::nn::Linear(torch::nn::LinearOptions(in_features, hidden_features).bias(bias)));
  fc2 = register_module("fc2", torch::nn::Linear(torch::nn::LinearOptions(hidden_features, out_features).bias(bias)));
}

at::Tensor MlpImpl::forward(const at::Tensor& x) { return fc2->forward(at::gelu(fc1->forward(x))); }

LayerScaleImpl::LayerScaleImpl(int64_t dim, double init_value) {
  gamma = register_parameter("gamma", at::full({dim}, init_value));
}

BlockImpl::BlockImpl(const BlockOptions& o) {
  norm1 = register_module("norm1", torch::nn::LayerNorm(torch::nn::LayerNormOptions({o.dim}).eps(o.norm_eps)));
  attn = register_module("attn", Attention(AttentionOptions{o.dim, o.num_heads, o.qkv_bias, o.proj_bias, o.qk_norm,
                                                            o.rope_frequency, o.kernel}));
  ls1 = register_module("ls1", LayerScale(o.dim, o.init_values));
  norm2 = register_module("norm2", torch::nn::LayerNorm(torch::nn::LayerNormOptions({o.dim}).eps(o.norm_eps)));
  const auto hidden = static_cast<int64_t>(o.dim * o.mlp_ratio);
  mlp = register_module("mlp", Mlp(o.dim, hidden, o.dim, o.ffn_bias));
  ls2 = register_module("ls2", LayerScale(o.dim, o.init_values));
}

at::Tensor BlockImpl::forward(const at::Tensor& x, const at::Tensor& positions) {
  auto y = x + ls1->forward(attn->forward(norm1->forward(x), positions));
  return y + ls2->forward(mlp->forward(norm2->forward(y)));
}

}  // namespace trig::model
