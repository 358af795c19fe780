#include "trig/model/dinov2.h"

#include <ATen/ATen.h>

#include <cmath>

namespace trig::model {

PatchEmbedImpl::PatchEmbedImpl(int64_t patch_size, int64_t in_chans, int64_t embed_dim) {
  proj = register_module("proj", torch::nn::Conv2d(torch::nn::Conv2dOptions(in_chans, embed_dim, patch_size).stride(patch_size)));
}

at::Tensor PatchEmbedImpl::forward(const at::Tensor& images) {
  return proj->forward(images).flatten(2).transpose(1, 2);
}

DinoVisionTransformerImpl::DinoVisionTransformerImpl(const DinoOptions& o) : options_(o) {
  const int64_t grid = o.img_size / o.patch_size;
  cls_token = register_parameter("cls_token", at::zeros({1, 1, o.embed_dim}));
  pos_embed = register_parameter("pos_embed", at::randn({1, 1 + grid * grid, o.embed_dim}) * 0.02);
  if (o.num_register_tokens > 0) {
    register_tokens = register_parameter("register_tokens", at::zeros({1, o.num_register_tokens, o.embed_dim}));
  }
  mask_token = register_parameter("mask_token", at::zeros({1, o.embed_dim}));
  patch_embed = register_module("patch_embed", PatchEmbed(o.patch_size, 3, o.embed_dim));
  blocks = register_module("blocks", torch::nn::ModuleList());
  BlockOptions bo;
  bo.dim = o.embed_dim;
  bo.num_heads = o.num_heads;
  bo.mlp_ratio = o.mlp_ratio;
  bo.init_values = o.init_values;
  bo.norm_eps = o.norm_eps;
  bo.kernel = o.kernel;
  for (int64_t i = 0; i < o.depth; ++i) blocks->push_back(Block(bo));
  norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({o.embed_dim}).eps(o.norm_eps)));
}

at::Tensor DinoVisionTransformerImpl::interpolate_pos_encoding(int64_t height, int64_t width, at::ScalarType dtype) {
  const int64_t n = pos_embed.size(1) - 1;
  const int64_t hp = height / options_.patch_size, wp = width / options_.patch_size;
  // DINOv2 uses the stored table as-is only for a square input with the stored patch count.
  if (hp * wp == n && height == width) return pos_embed;
  const int64_t m = static_cast<int64_t>(std::llround(std::sqrt(static_cast<double>(n))));
  TORCH_CHECK(m * m == n, "DINOv2 pos_embed must hold a square grid, got ", n, " patch entries");
  const int64_t dim = pos_embed.size(2);
  const auto table = pos_embed.to(at::kFloat);
  const auto cls = table.narrow(1, 0, 1);
  const auto grid = table.narrow(1, 1, n).reshape({1, m, m, dim}).permute({0, 3, 1, 2});
  // Antialiased bicubic (Keys a = -0.5, PIL-like) resized to the target grid by size (offset 0),
  // exactly F.interpolate(mode="bicubic", antialias=True, size=(hp, wp)).
  const auto resized = at::_upsample_bicubic2d_aa(grid, {hp, wp}, /*align_corners=*/false, c10::nullopt, c10::nullopt);
  const auto patches = resized.permute({0, 2, 3, 1}).reshape({1, hp * wp, dim});
  return at::cat({cls, patches}, 1).to(dtype);
}

at::Tensor DinoVisionTransformerImpl::forward(const at::Tensor& images) {
  TORCH_CHECK(images.dim() == 4 && images.size(1) == 3, "DINOv2: expected images [N,3,H,W], got ", images.sizes());
  const int64_t h = images.size(2), w = images.size(3);
  TORCH_CHECK(h % options_.patch_size == 0 && w % options_.patch_size == 0, "DINOv2: image size ", h, "x", w,
              " is not a multiple of the patch size ", options_.patch_size);
  const int64_t batch = images.size(0);
  auto x = patch_embed->forward(images);
  x = at::cat({cls_token.expand({batch, -1, -1}).to(x.scalar_type()), x}, 1);
  x = x + interpolate_pos_encoding(h, w, x.scalar_type());
  if (register_tokens.defined()) {
    // Registers go right after cls, without a position embedding.
    x = at::cat({x.narrow(1, 0, 1), register_tokens.expand({batch, -1, -1}).to(x.scalar_type()), x.narrow(1, 1, x.size(1) - 1)}, 1);
  }
  for (const auto& block : *blocks) x = block->as<BlockImpl>()->forward(x);
  x = norm->forward(x);
  const int64_t skip = 1 + options_.num_register_tokens;
  return x.narrow(1, skip, x.size(1) - skip);
}

}  // namespace trig::model
