#include "trig/model/layers.h"

#include <torch/version.h>

#include <ATen/ATen.h>
#include <c10/core/impl/LocalDispatchKeySet.h>
#include <torch/csrc/autograd/autograd.h>
#include <torch/csrc/autograd/custom_function.h>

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

int64_t chunk_rows(int64_t batch_heads, int64_t keys, int64_t element_size, int64_t rows) {
  const int64_t row_bytes = batch_heads * keys * element_size;
  return std::max<int64_t>(1, std::min<int64_t>(rows, g_chunk_bytes.load() / std::max<int64_t>(1, row_bytes)));
}

// Exact attention with bounded memory on q, k, v [BH, N, D] (contiguous; q already scaled): for each
// chunk of queries, scores = q·kᵀ into one reused buffer, softmax in place, then scores·v written
// into the output rows. Runs without autograd (the Function below supplies the backward).
at::Tensor chunked_forward(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v) {
  const int64_t bh = q.size(0), nq = q.size(1), d = q.size(2), nk = k.size(1);
  const auto kt = k.transpose(1, 2);
  const int64_t chunk = chunk_rows(bh, nk, q.element_size(), nq);
  auto out = at::empty({bh, nq, d}, q.options());
  auto buffer = at::empty({bh, chunk, nk}, q.options());
  for (int64_t start = 0; start < nq; start += chunk) {
    const int64_t len = std::min(chunk, nq - start);
    // The last, shorter chunk gets its own buffer: a narrowed view of the full one is not
    // contiguous, and the in-place softmax must not go through a copy.
    auto scores = len == chunk ? buffer : at::empty({bh, len, nk}, q.options());
    at::bmm_out(scores, q.narrow(1, start, len), kt);
    at::_softmax_out(scores, scores, -1, false);
    auto rows = out.narrow(1, start, len);  // contiguous per batch-head
    at::bmm_out(rows, scores, v);
  }
  return out;
}

// Autograd for the chunked kernel that keeps memory bounded in training too: only q, k, v and the
// output are saved; the backward recomputes each chunk's softmax P and accumulates
//   dV += Pᵀ·dO,  dS = P ∘ (dO·Vᵀ − rowsum(dO ∘ O)),  dQ = dS·K,  dK += dSᵀ·Q   (q pre-scaled).
struct ChunkedAttention : public torch::autograd::Function<ChunkedAttention> {
  static at::Tensor forward(torch::autograd::AutogradContext* ctx, const at::Tensor& q, const at::Tensor& k,
                            const at::Tensor& v) {
    auto out = chunked_forward(q, k, v);
    ctx->save_for_backward({q, k, v, out});
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto &q = saved[0], &k = saved[1], &v = saved[2], &out = saved[3];
    const auto grad_out = grads[0].contiguous();
    const int64_t bh = q.size(0), nq = q.size(1), nk = k.size(1);
    const auto kt = k.transpose(1, 2), vt = v.transpose(1, 2);
    auto dq = at::empty_like(q), dk = at::zeros_like(k), dv = at::zeros_like(v);
    const int64_t chunk = chunk_rows(2 * bh, nk, q.element_size(), nq);  // two score-sized buffers
    for (int64_t start = 0; start < nq; start += chunk) {
      const int64_t len = std::min(chunk, nq - start);
      const auto qc = q.narrow(1, start, len), doc = grad_out.narrow(1, start, len);
      auto p = at::bmm(qc, kt);
      at::_softmax_out(p, p, -1, false);
      dv.baddbmm_(p.transpose(1, 2), doc);
      auto ds = at::bmm(doc, vt);
      ds.sub_((doc * out.narrow(1, start, len)).sum(-1, /*keepdim=*/true)).mul_(p);
      auto dqc = dq.narrow(1, start, len);
      at::bmm_out(dqc, ds, k);
      dk.baddbmm_(ds.transpose(1, 2), qc);
    }
    return {dq, dk, dv};
  }
};

at::Tensor chunked_attention(const at::Tensor& q_in, const at::Tensor& k_in, const at::Tensor& v_in) {
  const int64_t b = q_in.size(0), h = q_in.size(1), nq = q_in.size(2), d = q_in.size(3), nk = k_in.size(2);
  // Fold the scale into q once (N·D multiplies instead of N·N).
  const double scale = 1.0 / std::sqrt(static_cast<double>(d));
  const auto q = (q_in * scale).reshape({b * h, nq, d}).contiguous();
  const auto k = k_in.reshape({b * h, nk, d}).contiguous();
  const auto v = v_in.reshape({b * h, nk, d}).contiguous();
  if (c10::impl::tls_is_dispatch_key_included(c10::DispatchKey::Tracer)) {
    // Being traced for TorchScript export: the same chunks through plain functional ops, so that the
    // exported graph has no out= variants and runs with or without autograd wherever it is loaded.
    const auto kt = k.transpose(1, 2);
    const int64_t chunk = chunk_rows(b * h, nk, q.element_size(), nq);
    std::vector<at::Tensor> parts;
    for (int64_t start = 0; start < nq; start += chunk) {
      const int64_t len = std::min(chunk, nq - start);
      parts.push_back(at::bmm(at::softmax(at::bmm(q.narrow(1, start, len), kt), -1), v));
    }
    return (parts.size() == 1 ? parts[0] : at::cat(parts, 1)).view({b, h, nq, d});
  }
  if (at::GradMode::is_enabled() && (q.requires_grad() || k.requires_grad() || v.requires_grad())) {
    return ChunkedAttention::apply(q, k, v).view({b, h, nq, d});
  }
  return chunked_forward(q, k, v).view({b, h, nq, d});
}

struct CheckpointHolder : torch::CustomClassHolder {
  CheckpointFunction fn;
};

struct Checkpointed : public torch::autograd::Function<Checkpointed> {
  static torch::autograd::variable_list forward(torch::autograd::AutogradContext* ctx, c10::intrusive_ptr<CheckpointHolder> holder,
                                                at::TensorList input_list) {
    // A TensorList (not a std::vector) so that autograd sees each input as a variable.
    const std::vector<at::Tensor> inputs(input_list.begin(), input_list.end());
    ctx->saved_data["fn"] = c10::IValue::make_capsule(holder);
    ctx->save_for_backward(inputs);
    return holder->fn(inputs);  // custom-function forwards run without grad: nothing is kept
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx, torch::autograd::variable_list grads) {
    const auto capsule = ctx->saved_data["fn"].toCapsule();
    const auto& fn = static_cast<CheckpointHolder*>(capsule.get())->fn;
    std::vector<at::Tensor> inputs;
    for (const auto& s : ctx->get_saved_variables())
      inputs.push_back(s.defined() && s.requires_grad() ? s.detach().requires_grad_(true) : s);
    std::vector<at::Tensor> outputs;
    {
      at::AutoGradMode enable(true);
      outputs = fn(inputs);
    }
    std::vector<at::Tensor> roots, root_grads;
    for (size_t i = 0; i < outputs.size(); ++i) {
      if (outputs[i].requires_grad() && grads[i].defined()) {
        roots.push_back(outputs[i]);
        root_grads.push_back(grads[i]);
      }
    }
    if (!roots.empty()) torch::autograd::backward(roots, root_grads);
    torch::autograd::variable_list result{at::Tensor()};  // for `holder`
    for (const auto& x : inputs) result.push_back(x.defined() && x.requires_grad() ? x.grad() : at::Tensor());
    return result;
  }
};

}  // namespace

std::vector<at::Tensor> checkpoint(const CheckpointFunction& fn, const std::vector<at::Tensor>& inputs) {
  if (!at::GradMode::is_enabled()) return fn(inputs);
  auto holder = c10::make_intrusive<CheckpointHolder>();
  holder->fn = fn;
  return Checkpointed::apply(holder, at::TensorList(inputs));
}

namespace {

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
    case AttentionKernel::kSdpa:
      TORCH_CHECK(compat::kHasScaledDotProductAttention, "attention kernel 'sdpa' needs LibTorch >= 2.0 (this is ",
                  TORCH_VERSION, "); use 'chunked'");
      return compat::scaled_dot_product_attention(q, k, v);
    case AttentionKernel::kAuto:
    default:
      return softmax_attention(q, k, v, resolve_attention_kernel(AttentionKernel::kAuto));
  }
}

at::Tensor banded_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, const TimeBand& band,
                            AttentionKernel kernel) {
  TORCH_CHECK(band.enabled() && band.window >= 0, "banded_attention: a band needs block > 0 and window >= 0");
  const int64_t n = q.size(2), blk = band.block;
  TORCH_CHECK(n % blk == 0 && k.size(2) == n && v.size(2) == n, "banded_attention: ", n,
              " tokens are not whole blocks of ", blk, " (or k, v differ: ", k.sizes(), ", ", v.sizes(), ")");
  const int64_t frames = n / blk;
  std::vector<at::Tensor> rows;
  rows.reserve(static_cast<size_t>(frames));
  for (int64_t t = 0; t < frames; ++t) {
    const int64_t begin = band.range_begin(t);
    auto keys = k.narrow(2, begin * blk, (t + 1 - begin) * blk);
    auto values = v.narrow(2, begin * blk, (t + 1 - begin) * blk);
    if (band.adds_anchor(t)) {
      // The anchor block and the window: one small copy of keys per query block, never a (T·block)² mask.
      keys = at::cat({k.narrow(2, 0, blk), keys}, 2);
      values = at::cat({v.narrow(2, 0, blk), values}, 2);
    }
    rows.push_back(softmax_attention(q.narrow(2, t * blk, blk).contiguous(), keys.contiguous(), values.contiguous(), kernel));
  }
  return frames == 1 ? rows[0] : at::cat(rows, 2);
}

KvRing::KvRing(int64_t batch, int64_t heads, int64_t block, int64_t head_dim, const TimeBand& band,
               const at::TensorOptions& options)
    : band_(band), block_(block), slots_(slots_for(band)) {
  TORCH_CHECK(band.window >= 0 && block > 0, "KvRing: window must be >= 0 and block > 0, got ", band.window, ", ", block);
  keys = at::zeros({batch, heads, slots_ * block, head_dim}, options);
  values = at::zeros({batch, heads, slots_ * block, head_dim}, options);
}

int64_t KvRing::slot_of(int64_t t) const {
  const int64_t cycle = band_.window + 1;
  if (band_.anchor) return t == 0 ? 0 : 1 + (t - 1) % cycle;
  return t % cycle;
}

int64_t KvRing::valid_after(int64_t t) const {
  const int64_t cycle = band_.window + 1;
  return band_.anchor ? 1 + std::min(t, cycle) : std::min(t + 1, cycle);
}

int64_t KvRing::bytes() const {
  return defined() ? static_cast<int64_t>(keys.numel() * keys.element_size() + values.numel() * values.element_size()) : 0;
}

AttentionKernel resolve_attention_kernel(AttentionKernel kernel) {
  if (kernel != AttentionKernel::kAuto) return kernel;
  return compat::kHasScaledDotProductAttention ? AttentionKernel::kSdpa : AttentionKernel::kChunked;
}

const char* attention_kernel_name(AttentionKernel kernel) {
  switch (kernel) {
    case AttentionKernel::kSdpa: return "sdpa";
    case AttentionKernel::kChunked: return "chunked";
    case AttentionKernel::kMaterialized: return "materialized";
    case AttentionKernel::kAuto:
    default: return "auto";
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

std::tuple<at::Tensor, at::Tensor, at::Tensor> AttentionImpl::project(const at::Tensor& x, const at::Tensor& positions) {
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
  return {q, k, v};
}

at::Tensor AttentionImpl::forward(const at::Tensor& x, const at::Tensor& positions, const TimeBand& band) {
  const int64_t b = x.size(0), n = x.size(1), c = x.size(2);
  const auto [q, k, v] = project(x, positions);
  const auto out = band.enabled() ? banded_attention(q, k, v, band, options_.kernel)
                                  : softmax_attention(q.contiguous(), k.contiguous(), v.contiguous(), options_.kernel);
  return proj->forward(out.transpose(1, 2).reshape({b, n, c}));
}

at::Tensor AttentionImpl::step(const at::Tensor& x, const at::Tensor& positions, KvRing& cache, int64_t t) {
  const int64_t b = x.size(0), n = x.size(1), c = x.size(2);
  TORCH_CHECK(cache.defined() && n == cache.block() && cache.keys.size(0) == b, "Attention::step: expected [",
              cache.defined() ? cache.keys.size(0) : 0, ", ", cache.block(), ", C] tokens for the cache, got ", x.sizes());
  const auto [q, k, v] = project(x, positions);
  const int64_t slot = cache.slot_of(t), valid = cache.valid_after(t);
  cache.keys.narrow(2, slot * n, n).copy_(k);
  cache.values.narrow(2, slot * n, n).copy_(v);
  const auto keys = cache.keys.narrow(2, 0, valid * n), values = cache.values.narrow(2, 0, valid * n);
  const auto out = softmax_attention(q.contiguous(), keys, values, options_.kernel);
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

at::Tensor BlockImpl::forward(const at::Tensor& x, const at::Tensor& positions, const TimeBand& band) {
  auto y = x + ls1->forward(attn->forward(norm1->forward(x), positions, band));
  return y + ls2->forward(mlp->forward(norm2->forward(y)));
}

at::Tensor BlockImpl::step(const at::Tensor& x, const at::Tensor& positions, KvRing& cache, int64_t t) {
  auto y = x + ls1->forward(attn->step(norm1->forward(x), positions, cache, t));
  return y + ls2->forward(mlp->forward(norm2->forward(y)));
}

}  // namespace trig::model
