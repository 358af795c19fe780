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

#include <cstdint>
#include <functional>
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
  // x [B, N, C]; positions [B, N, 2] or undefined (no RoPE).
  at::Tensor forward(const at::Tensor& x, const at::Tensor& positions = {});
  const AttentionOptions& options() const { return options_; }
  void set_kernel(AttentionKernel kernel) { options_.kernel = kernel; }

  torch::nn::Linear qkv{nullptr}, proj{nullptr};
  torch::nn::LayerNorm q_norm{nullptr}, k_norm{nullptr};

 private:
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
  at::Tensor forward(const at::Tensor& x, const at::Tensor& positions = {});

  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
  Attention attn{nullptr};
  LayerScale ls1{nullptr}, ls2{nullptr};
  Mlp mlp{nullptr};
};
TORCH_MODULE(Block);

}  // namespace trig::model
