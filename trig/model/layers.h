#pragma once
// Shared transformer layers: one implementation of attention, MLP, LayerScale and the pre-norm block
// for the DINOv2 backbone, the STSA aggregator and the camera-head trunk (as VGGT shares one Block
// class), so their state-dict keys are identical: norm1, attn.qkv, attn.q_norm, attn.k_norm,
// attn.proj, ls1.gamma, norm2, mlp.fc1, mlp.fc2, ls2.gamma (vggt.md §4).
//
// Shapes: tokens x [B, N, C]; RoPE positions [B, N, 2] int64 as (y, x); attention tensors
// q, k, v [B, heads, N, head_dim].

#include <torch/nn/module.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include <algorithm>
#include <cstdint>
#include <functional>
#include <tuple>
#include <vector>

namespace trig::model {

enum class AttentionKernel {
  kAuto,          // kSdpa when LibTorch >= 2.0, else kChunked
  kSdpa,          // at::scaled_dot_product_attention (LibTorch >= 2.0): flash / memory-efficient kernels
  kChunked,       // queries in chunks, exact softmax per row; peak memory bounded by the chunk
  kMaterialized,  // the plain softmax(q·kᵀ/√d)·v with the whole score matrix (reference / tests)
};

// The kernel kAuto stands for in this build, and a kernel's config name ("sdpa", "chunked", ...).
AttentionKernel resolve_attention_kernel(AttentionKernel kernel);
const char* attention_kernel_name(AttentionKernel kernel);

// Upper bound on the score block one chunk may hold (bytes); default 64 MiB.
void set_attention_chunk_bytes(int64_t bytes);
int64_t attention_chunk_bytes();

// softmax(q·kᵀ/√D)·v over q, k, v [B, H, N, D] (no mask, no dropout) -> [B, H, Nq, D].
at::Tensor softmax_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                             AttentionKernel kernel = AttentionKernel::kAuto);

// VGGT's 2-D rotary embedding (vggt.md §3.3): the first half of the head dim rotates by the y
// position, the second half by x; "rotate-half" convention; θ_i = p · frequency^(−2i/(D/2)).
// x [B, H, N, D], positions [B, N, 2] int64.
at::Tensor rope_2d(const at::Tensor& x, const at::Tensor& positions, double frequency);

// Positions for frames laid out as [num_special tokens at (0,0), then hp×wp patches in raster order at
// (row+1, col+1)] (VGGT's aggregator) -> [batch, num_special + hp·wp, 2] int64.
at::Tensor patch_positions(int64_t batch, int64_t hp, int64_t wp, int64_t num_special, c10::Device device);

// Activation checkpointing (torch.utils.checkpoint's re-entrant form): runs fn(inputs) keeping none of
// its intermediate activations and recomputes them during the backward pass, trading one extra
// forward for memory (VGGT trains with it). Gradients reach the inputs and every parameter fn uses
// (accumulated into .grad by the inner backward). fn must be deterministic (no dropout, no RNG), and
// at least one input must require grad, otherwise no gradient flows (as in PyTorch). Outside grad
// mode this is just fn(inputs).
using CheckpointFunction = std::function<std::vector<at::Tensor>(const std::vector<at::Tensor>&)>;
std::vector<at::Tensor> checkpoint(const CheckpointFunction& fn, const std::vector<at::Tensor>& inputs);

// The causal mode's attention band (model.causal; DESIGN §6 "Long drives"; docs/streaming.md). A
// sequence is laid out as consecutive timestamp blocks of `block` tokens; the queries of timestamp t
// see the anchor block (timestamp 0) when `anchor`, the blocks of timestamps max(0, t − window) … t − 1
// and their own. block == 0: no band (full attention). There is no time index in the RoPE, so the
// order of the visible blocks does not matter.
struct TimeBand {
  int64_t block = 0;
  int64_t window = 0;
  bool anchor = true;
  bool enabled() const { return block > 0; }
  // The first timestamp of t's contiguous key range; the anchor block is added when it lies before it.
  int64_t range_begin(int64_t t) const { return std::max<int64_t>(0, t - window); }
  bool adds_anchor(int64_t t) const { return anchor && range_begin(t) > 0; }
};

// model.causal as the modules take it: which attention is banded, and how.
struct CausalMode {
  bool enabled = false;
  int64_t window = 8;      // K: the timestamps before the current one that stay visible
  bool anchor = true;      // timestamp 0 (of the drive or segment) stays visible too
  bool rig_window = true;  // Rig (global) layers: the band (window) or only the current timestamp (timestamp)
  TimeBand band(int64_t block) const { return enabled ? TimeBand{block, window, anchor} : TimeBand{}; }
};

// softmax attention restricted to a band over q, k, v [B,H,T·block,D]: one query block per timestamp
// against its narrowed key range (plus the anchor block): exact, differentiable, no dense mask.
at::Tensor banded_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, const TimeBand& band,
                            AttentionKernel kernel = AttentionKernel::kAuto);

// The step path's key/value cache of one attention block: a ring of timestamp slots, preallocated once,
// keys stored after q/k-norm and RoPE and written in place (never concatenated). With the anchor,
// slot 0 holds timestamp 0 and timestamps t >= 1 cycle through slots 1 … window + 1; without it all
// timestamps cycle through window + 1 slots. After writing timestamp t the valid slots are a prefix,
// so a step attends to keys.narrow(2, 0, valid_after(t)·block) (the whole buffer once warm).
class KvRing {
 public:
  KvRing() = default;
  // keys and values [batch, heads, slots·block, head_dim].
  KvRing(int64_t batch, int64_t heads, int64_t block, int64_t head_dim, const TimeBand& band, const at::TensorOptions& options);
  static int64_t slots_for(const TimeBand& band) { return band.window + 1 + (band.anchor ? 1 : 0); }
  int64_t slot_of(int64_t t) const;
  int64_t valid_after(int64_t t) const;
  int64_t block() const { return block_; }
  int64_t slots() const { return slots_; }
  bool defined() const { return keys.defined(); }
  int64_t bytes() const;  // keys + values
  at::Tensor keys, values;

 private:
  TimeBand band_;
  int64_t block_ = 0, slots_ = 0;
};

struct AttentionOptions {
  int64_t dim = 1024;
  int64_t num_heads = 16;
  bool qkv_bias = true;
  bool proj_bias = true;
  bool qk_norm = false;         // LayerNorm over head_dim on q and k (eps 1e-5), before RoPE
  double rope_frequency = 0.0;  // 0: no RoPE; VGGT's aggregator uses 100
  AttentionKernel kernel = AttentionKernel::kAuto;
};

class AttentionImpl : public torch::nn::Module {
 public:
  explicit AttentionImpl(const AttentionOptions& options);
  // x [B, N, C]; positions [B, N, 2] or undefined (no RoPE); band: the causal band over N (or none).
  at::Tensor forward(const at::Tensor& x, const at::Tensor& positions = {}, const TimeBand& band = {});
  // The step path: x [B, block, C] are timestamp t's tokens; their keys and values are written into
  // `cache` (at its slot for t) and the queries attend to the cache's valid slots.
  at::Tensor step(const at::Tensor& x, const at::Tensor& positions, KvRing& cache, int64_t t);
  int64_t head_dim() const { return options_.dim / options_.num_heads; }
  const AttentionOptions& options() const { return options_; }
  void set_kernel(AttentionKernel kernel) { options_.kernel = kernel; }

  torch::nn::Linear qkv{nullptr}, proj{nullptr};
  torch::nn::LayerNorm q_norm{nullptr}, k_norm{nullptr};

 private:
  // q, k, v [B, heads, N, head_dim], q and k normalised and rotated.
  std::tuple<at::Tensor, at::Tensor, at::Tensor> project(const at::Tensor& x, const at::Tensor& positions);
  AttentionOptions options_;
};
TORCH_MODULE(Attention);

class MlpImpl : public torch::nn::Module {
 public:
  MlpImpl(int64_t in_features, int64_t hidden_features, int64_t out_features, bool bias = true);
  at::Tensor forward(const at::Tensor& x);  // fc2(GELU_exact(fc1(x)))
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
};
TORCH_MODULE(Mlp);

class LayerScaleImpl : public torch::nn::Module {
 public:
  LayerScaleImpl(int64_t dim, double init_value);
  at::Tensor forward(const at::Tensor& x) { return x * gamma; }
  at::Tensor gamma;
};
TORCH_MODULE(LayerScale);

struct BlockOptions {
  int64_t dim = 1024;
  int64_t num_heads = 16;
  double mlp_ratio = 4.0;
  bool qkv_bias = true;
  bool proj_bias = true;
  bool ffn_bias = true;
  double init_values = 0.01;  // LayerScale init (DINO: 1.0)
  double norm_eps = 1e-5;     // norm1/norm2 eps (DINO: 1e-6)
  bool qk_norm = false;
  double rope_frequency = 0.0;
  AttentionKernel kernel = AttentionKernel::kAuto;
};

// Pre-norm transformer block: x + ls1(attn(norm1(x))), then + ls2(mlp(norm2(·))).
class BlockImpl : public torch::nn::Module {
 public:
  explicit BlockImpl(const BlockOptions& options);
  at::Tensor forward(const at::Tensor& x, const at::Tensor& positions = {}, const TimeBand& band = {});
  at::Tensor step(const at::Tensor& x, const at::Tensor& positions, KvRing& cache, int64_t t);  // AttentionImpl::step

  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
  Attention attn{nullptr};
  LayerScale ls1{nullptr}, ls2{nullptr};
  Mlp mlp{nullptr};
};
TORCH_MODULE(Block);

}  // namespace trig::model
