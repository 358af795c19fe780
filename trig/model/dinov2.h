#pragma once
// DINOv2 ViT with register tokens, as VGGT builds it for `aggregator.patch_embed` (vggt.md §3.1):
// conv patch embedding, [cls, registers, patches] tokens, learned position embedding (resampled with
// antialiased bicubic to the input's patch grid), pre-norm blocks (LN eps 1e-6, LayerScale, no qk-norm,
// no RoPE) and a final LayerNorm. Keys equal the official DINOv2 / VGGT ones: cls_token, pos_embed,
// register_tokens, mask_token, patch_embed.proj.{weight,bias}, blocks.{i}.*, norm.*.

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/normalization.h>

#include "trig/model/layers.h"

namespace trig::model {

struct DinoOptions {
  int64_t img_size = 518;  // the pos_embed grid is (img_size / patch_size)² = 37² (+1 cls)
  int64_t patch_size = 14;
  int64_t embed_dim = 1024;  // ViT-L/14
  int64_t depth = 24;
  int64_t num_heads = 16;
  double mlp_ratio = 4.0;
  int64_t num_register_tokens = 4;
  double init_values = 1.0;  // LayerScale init (real values come from checkpoints)
  double norm_eps = 1e-6;
  AttentionKernel kernel = AttentionKernel::kAuto;
};

class PatchEmbedImpl : public torch::nn::Module {
 public:
  PatchEmbedImpl(int64_t patch_size, int64_t in_chans, int64_t embed_dim);
  at::Tensor forward(const at::Tensor& images);  // [N,3,H,W] -> [N, P, D], raster order
  torch::nn::Conv2d proj{nullptr};
};
TORCH_MODULE(PatchEmbed);

class DinoVisionTransformerImpl : public torch::nn::Module {
 public:
  explicit DinoVisionTransformerImpl(const DinoOptions& options);
  // images [N,3,H,W] (already ImageNet-normalised), H and W multiples of the patch size ->
  // final-norm patch tokens [N, P, D] (cls and registers dropped), P = (H/14)·(W/14).
  at::Tensor forward(const at::Tensor& images);
  // The position embedding for an H×W input: [1, 1 + P, D].
  at::Tensor interpolate_pos_encoding(int64_t height, int64_t width, at::ScalarType dtype);
  const DinoOptions& options() const { return options_; }

  at::Tensor cls_token, pos_embed, register_tokens, mask_token;
  PatchEmbed patch_embed{nullptr};
  torch::nn::ModuleList blocks{nullptr};
  torch::nn::LayerNorm norm{nullptr};

 private:
  DinoOptions options_;
};
TORCH_MODULE(DinoVisionTransformer);

}  // namespace trig::model
