#pragma once
// The STSA aggregator (paper §Sparse Temporal–Spatial Attention; DESIGN §1, §6) — VGGT's Aggregator
// generalised to a per-layer schedule of attention kinds.
//
// Token layout: images [B,S,3,H,W] with S = T·C views, time-major (s = t·C + c); each view becomes
// P' = 1 + R + P tokens [camera, R registers, P patches] of width D. Attention kinds:
//  - frame:    within one view          (B·S, P', D)
//  - temporal: one camera over all T    (B·C, T·P', D)
//  - global:   all views                (B, S·P', D)
// A layer runs a list of blocks; schedules (rig layers L, default {0,4,11,17,23}):
//  - trig:        frame_blocks.l → temporal_blocks.l, and at l ∈ L also rig_frame_blocks.l → global_blocks.l
//  - vggt:        frame_blocks.l → global_blocks.l at every layer (VGGT; loads VGGT weights as-is)
//  - no_rig:      frame → temporal;  frame_only: frame;  global_only: frame, plus rig_frame → global at l ∈ L
//  - rig3:        trig with L = {0,11,23}
// Each layer's output for the heads is [first frame-attention output ‖ layer output] (B,S,P',2D),
// which is VGGT's frame‖global concatenation in VGGT mode.
//
// Causal mode (AggregatorOptions::causal, model.causal): temporal blocks see, per camera, the anchor
// timestamp + the last K timestamps + the current one; global blocks see the C views of those
// timestamps (rig scope "window") or the C views of the current timestamp only ("timestamp"). The
// batch path bands the attention (banded_attention); the step path (AggregatorImpl::step) runs one
// timestamp against per-block KvRing caches and equals the batch path's rows for that timestamp.

#include <torch/nn/module.h>
#include <torch/nn/modules/container/moduledict.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/linear.h>

#include <functional>
#include <string>
#include <vector>

#include "trig/model/dinov2.h"
#include "trig/model/layers.h"
#include "trig/model/pose_prior.h"

namespace trig::model {

enum class BlockKind { kFrame, kTemporal, kRigFrame, kGlobal };

struct AggregatorOptions {
  int64_t img_size = 518;
  int64_t patch_size = 14;
  int64_t embed_dim = 1024;
  int64_t depth = 24;
  int64_t num_heads = 16;
  double mlp_ratio = 4.0;
  int64_t num_register_tokens = 4;
  bool qk_norm = true;
  double rope_frequency = 100.0;
  double init_values = 0.01;
  std::string schedule = "trig";  // trig | vggt | no_rig | frame_only | global_only | rig3
  std::vector<int64_t> rig_layers;  // empty: the schedule's default
  PriorType prior = PriorType::kDecoupled;
  DinoOptions dino;
  AttentionKernel kernel = AttentionKernel::kAuto;
  bool checkpoint_activations = false;  // training: recompute each block in the backward pass
  CausalMode causal;
};

// The blocks each layer runs, in order.
std::vector<std::vector<BlockKind>> build_schedule(const std::string& schedule, int64_t depth,
                                                   std::vector<int64_t> rig_layers);
const char* block_group_name(BlockKind kind);  // "frame_blocks", "temporal_blocks", ...

// Runs `block` over tokens [B·S, P', D] (views time-major, S = T·C) with the attention layout of
// `kind` (frame and rig-frame: per view; temporal: per camera over T; global: all views) and returns
// the tokens in the same [B·S, P', D] layout. positions [B·S, P', 2].
// causal: the band of the causal mode (temporal and global kinds).
at::Tensor run_block(BlockImpl& block, BlockKind kind, const at::Tensor& tokens, const at::Tensor& positions,
                     int64_t batch, int64_t frames, const CausalMode& causal = {});

// The step path's state of one stream: the caches of every temporal and global block, preallocated
// by AggregatorImpl::begin_stream for a fixed batch, camera count and input size.
struct AggregatorStreamState {
  int64_t batch = 0, cameras = 0, height = 0, width = 0;
  int64_t timestamps = 0;                  // stepped so far (the next step is timestamp `timestamps`)
  int64_t prior = -1;                      // -1: not yet known; 0: stepped without a prior; 1: with
  at::Tensor z_rig;                        // decoupled prior: the anchor's rig encoding [B,1,C,D]
  std::vector<std::vector<KvRing>> rings;  // [layer][block of the layer]; undefined for frame blocks
  int64_t bytes() const;                   // all caches, keys + values
};

struct AggregatorOutput {
  std::vector<at::Tensor> layers;  // one per layer, [B,S,P',2D]; undefined where not requested
  int64_t patch_start_idx = 0;     // 1 + registers
};

class AggregatorImpl : public torch::nn::Module {
 public:
  explicit AggregatorImpl(const AggregatorOptions& options);

  // images [B,S,3,H,W] in [0,1]; frames = T (S must be a multiple); pose_encoding [B,S,9] from
  // prepare_prior or undefined (no prior); prior_keep [B] bool or undefined (all kept).
  // keep_layers: which layer outputs to return (empty = all). traj_keep [B] bool or undefined (all
  // kept): false drops only the trajectory part of a decoupled prior (z_traj = 0; the rig stays).
  AggregatorOutput forward(const at::Tensor& images, int64_t frames, const at::Tensor& pose_encoding = {},
                           const at::Tensor& prior_keep = {}, const std::vector<int64_t>& keep_layers = {},
                           const at::Tensor& traj_keep = {});

  // The step path (causal mode only): caches for `batch` streams of `cameras` views at height×width.
  AggregatorStreamState begin_stream(int64_t batch, int64_t cameras, int64_t height, int64_t width,
                                     const at::TensorOptions& options) const;
  // One timestamp: images [B,C,3,H,W], pose_encoding [B,C,9] (relative to the anchor's camera 0, as
  // prepare_prior gives it) or undefined; traj_keep as in forward. Layers are [B,C,P',2D].
  AggregatorOutput step(const at::Tensor& images, AggregatorStreamState& state, const at::Tensor& pose_encoding = {},
                        const at::Tensor& traj_keep = {}, const std::vector<int64_t>& keep_layers = {});

  const AggregatorOptions& options() const { return options_; }
  const std::vector<std::vector<BlockKind>>& schedule() const { return schedule_; }
  int64_t num_injection_sites() const { return num_sites_; }
  void set_attention_kernel(AttentionKernel kernel);

  DinoVisionTransformer patch_embed{nullptr};
  at::Tensor camera_token, register_token;
  torch::nn::ModuleDict frame_blocks{nullptr}, temporal_blocks{nullptr}, rig_frame_blocks{nullptr}, global_blocks{nullptr};
  // Pose prior (absent with PriorType::kNone).
  torch::nn::Linear traj_encoder{nullptr}, rig_encoder{nullptr};
  torch::nn::ModuleList pose_embeddings{nullptr}, camera_adapters{nullptr};

  // Block `kind` of layer `layer` of the schedule (its checkpoint key, e.g. global_blocks.3).
  BlockImpl& block_at(size_t layer, BlockKind kind);

 private:
  // [B·S, D] added to the camera tokens at injection site k.
  at::Tensor injection(int64_t site, const at::Tensor& z_geo, const at::Tensor& pose_encoding, int64_t batch,
                       int64_t views);
  // The layers over tokens [B·views, P', D] (camera tokens already injected at site 0): run(l, i,
  // kind, x) is block i of layer l; the prior is injected after every frame block, and the kept
  // layers' [first frame ‖ output] returned.
  using LayerRunner = std::function<at::Tensor(size_t, size_t, BlockKind, const at::Tensor&)>;
  AggregatorOutput run_layers(at::Tensor tokens, const at::Tensor& z_geo, const at::Tensor& enc, int64_t batch, int64_t views,
                              const std::vector<int64_t>& keep_layers, const LayerRunner& run);
  at::Tensor patch_tokens(const at::Tensor& images);  // normalisation + DINOv2 -> [B·S, P, D]

  AggregatorOptions options_;
  std::vector<std::vector<BlockKind>> schedule_;
  int64_t num_sites_ = 0;
};
TORCH_MODULE(Aggregator);

}  // namespace trig::model
