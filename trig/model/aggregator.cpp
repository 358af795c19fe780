#include "trig/model/aggregator.h"
#include "trig/core/profiling.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <set>

#include "trig/core/config.h"

namespace trig::model {
namespace {

// Rig layers of the paper (§Sparse temporal–spatial composition) and of the 3-layer ablation.
const std::vector<int64_t> kPaperRigLayers = {0, 4, 11, 17, 23};
const std::vector<int64_t> kRig3Layers = {0, 11, 23};

// ImageNet statistics; VGGT hard-codes them as non-persistent buffers (vggt.md §2).
const double kMean[3] = {0.485, 0.456, 0.406};
const double kStd[3] = {0.229, 0.224, 0.225};

// One learned token for the reference view (index 0) and one shared by all others (index 1),
// expanded to [B·S, n, D] (VGGT's slice_expand_and_flatten).
at::Tensor expand_special(const at::Tensor& token, int64_t batch, int64_t views) {
  const int64_t n = token.size(2), d = token.size(3);
  const auto first = token.narrow(1, 0, 1).expand({batch, 1, n, d});
  const auto rest = token.narrow(1, 1, 1).expand({batch, views - 1, n, d});
  return at::cat({first, rest}, 1).reshape({batch * views, n, d});
}

// [B,T,1,1] float mask of the trajectory embedding z_traj[t] for clips whose trajectory is kept
// (traj_keep [B] bool). Frame 0 is always kept: the reference camera's pose there is the identity by
// definition, so it is known with the rig alone, and it is what tells a rig-only clip's frames apart
// in time (without it frames 0 and t > 0 of one camera get the same tokens, and the motion between
// them is as likely forward as backward: docs/learning.md, "Rig only").
at::Tensor rig_only_trajectory_mask(const at::Tensor& traj_keep, int64_t frames) {
  auto mask = traj_keep.view({-1, 1}).expand({traj_keep.size(0), frames}).clone();
  mask.select(1, 0).fill_(true);
  return mask.view({-1, frames, 1, 1});
}

}  // namespace

const char* block_group_name(BlockKind kind) {
  switch (kind) {
    case BlockKind::kFrame: return "frame_blocks";
    case BlockKind::kTemporal: return "temporal_blocks";
    case BlockKind::kRigFrame: return "rig_frame_blocks";
    case BlockKind::kGlobal: return "global_blocks";
  }
  return "?";
}

std::vector<std::vector<BlockKind>> build_schedule(const std::string& schedule, int64_t depth,
                                                   std::vector<int64_t> rig_layers) {
  check_choice(schedule, {"trig", "vggt", "no_rig", "frame_only", "global_only", "rig3"}, "model.schedule");
  const bool uses_rig = schedule == "trig" || schedule == "rig3" || schedule == "global_only";
  if (!uses_rig) rig_layers.clear();
  if (uses_rig && rig_layers.empty()) rig_layers = schedule == "rig3" ? kRig3Layers : kPaperRigLayers;
  std::set<int64_t> rig;
  for (int64_t l : rig_layers) {
    TORCH_CHECK(l >= 0 && l < depth, "rig layer ", l, " is outside the ", depth, "-layer aggregator");
    rig.insert(l);
  }
  std::vector<std::vector<BlockKind>> plan(depth);
  for (int64_t l = 0; l < depth; ++l) {
    auto& ops = plan[l];
    ops.push_back(BlockKind::kFrame);
    const bool is_rig = rig.count(l) > 0;
    if (schedule == "vggt") {
      ops.push_back(BlockKind::kGlobal);
    } else if (schedule == "trig" || schedule == "rig3") {
      ops.push_back(BlockKind::kTemporal);
      if (is_rig) ops.insert(ops.end(), {BlockKind::kRigFrame, BlockKind::kGlobal});
    } else if (schedule == "no_rig") {
      ops.push_back(BlockKind::kTemporal);
    } else if (schedule == "global_only") {
      if (is_rig) ops.insert(ops.end(), {BlockKind::kRigFrame, BlockKind::kGlobal});
    }
  }
  return plan;
}

at::Tensor run_block(BlockImpl& block, BlockKind kind, const at::Tensor& tokens, const at::Tensor& positions,
                     int64_t batch, int64_t frames, const CausalMode& causal) {
  const int64_t bs = tokens.size(0), pp = tokens.size(1), d = tokens.size(2);
  const int64_t s = bs / batch, t = frames, c = s / frames;
  switch (kind) {
    case BlockKind::kFrame:
    case BlockKind::kRigFrame:
      return block.forward(tokens, positions);
    case BlockKind::kTemporal: {
      // [B,T,C,P',D] -> [B·C, T·P', D]: one sequence per camera stream.
      const auto to_streams = [&](const at::Tensor& x, int64_t ch) {
        return x.reshape({batch, t, c, pp, ch}).permute({0, 2, 1, 3, 4}).reshape({batch * c, t * pp, ch});
      };
      const auto y = block.forward(to_streams(tokens, d), to_streams(positions, 2), causal.band(pp));
      return y.reshape({batch, c, t, pp, d}).permute({0, 2, 1, 3, 4}).reshape({bs, pp, d});
    }
    case BlockKind::kGlobal:
      if (causal.enabled && !causal.rig_window) {
        // Rig scope "timestamp": the C views of each timestamp by themselves (time-major: contiguous).
        return block.forward(tokens.reshape({batch * t, c * pp, d}), positions.reshape({batch * t, c * pp, 2})).reshape({bs, pp, d});
      }
      return block.forward(tokens.reshape({batch, s * pp, d}), positions.reshape({batch, s * pp, 2}), causal.band(c * pp))
          .reshape({bs, pp, d});
  }
  return tokens;
}

int64_t AggregatorStreamState::bytes() const {
  int64_t total = 0;
  for (const auto& layer : rings)
    for (const auto& r : layer) total += r.bytes();
  return total;
}

AggregatorImpl::AggregatorImpl(const AggregatorOptions& o) : options_(o) {
  TORCH_CHECK(o.dino.embed_dim == o.embed_dim, "the DINOv2 width (", o.dino.embed_dim,
              ") must equal the aggregator width (", o.embed_dim, ")");
  schedule_ = build_schedule(o.schedule, o.depth, o.rig_layers);
  patch_embed = register_module("patch_embed", DinoVisionTransformer(o.dino));
  camera_token = register_parameter("camera_token", at::randn({1, 2, 1, o.embed_dim}) * 1e-6);
  register_token = register_parameter("register_token", at::randn({1, 2, o.num_register_tokens, o.embed_dim}) * 1e-6);

  frame_blocks = register_module("frame_blocks", torch::nn::ModuleDict());
  int64_t frame_ops = 0;
  bool any[4] = {false, false, false, false};
  for (const auto& ops : schedule_) {
    for (auto k : ops) {
      any[static_cast<int>(k)] = true;
      if (k == BlockKind::kFrame || k == BlockKind::kRigFrame) ++frame_ops;
    }
  }
  // Groups are registered in VGGT's order so that the state-dict lists frame before global blocks.
  if (any[static_cast<int>(BlockKind::kGlobal)]) global_blocks = register_module("global_blocks", torch::nn::ModuleDict());
  if (any[static_cast<int>(BlockKind::kTemporal)]) temporal_blocks = register_module("temporal_blocks", torch::nn::ModuleDict());
  if (any[static_cast<int>(BlockKind::kRigFrame)]) rig_frame_blocks = register_module("rig_frame_blocks", torch::nn::ModuleDict());

  BlockOptions bo;
  bo.dim = o.embed_dim;
  bo.num_heads = o.num_heads;
  bo.mlp_ratio = o.mlp_ratio;
  bo.init_values = o.init_values;
  bo.qk_norm = o.qk_norm;
  bo.rope_frequency = o.rope_frequency;
  bo.kernel = o.kernel;
  for (size_t l = 0; l < schedule_.size(); ++l) {
    for (auto k : schedule_[l]) {
      torch::nn::ModuleDict group = k == BlockKind::kFrame      ? frame_blocks
                                    : k == BlockKind::kTemporal ? temporal_blocks
                                    : k == BlockKind::kRigFrame ? rig_frame_blocks
                                                                : global_blocks;
      group->update({{std::to_string(l), Block(bo).ptr()}});
    }
  }

  num_sites_ = o.prior == PriorType::kNone ? 0 : 1 + frame_ops;
  if (o.prior != PriorType::kNone) {
    if (o.prior == PriorType::kDecoupled) {
      traj_encoder = register_module("traj_encoder", torch::nn::Linear(9, o.embed_dim));
      rig_encoder = register_module("rig_encoder", torch::nn::Linear(9, o.embed_dim));
    } else {
      pose_embeddings = register_module("pose_embeddings", torch::nn::ModuleList());
      for (int64_t k = 0; k < num_sites_; ++k) pose_embeddings->push_back(torch::nn::Linear(9, o.embed_dim));
    }
    camera_adapters = register_module("camera_adapters", torch::nn::ModuleList());
    for (int64_t k = 0; k < num_sites_; ++k) {
      torch::nn::Linear adapter(o.embed_dim, o.embed_dim);
      // Zero-initialised so that a fresh prior path changes nothing (OmniVGGT's "ZeroConv").
      at::NoGradGuard no_grad;
      adapter->weight.zero_();
      adapter->bias.zero_();
      camera_adapters->push_back(adapter);
    }
  }
}

void AggregatorImpl::set_attention_kernel(AttentionKernel kernel) {
  options_.kernel = kernel;
  for (const auto& m : modules(/*include_self=*/false)) {
    if (auto* attn = m->as<AttentionImpl>()) attn->set_kernel(kernel);
  }
}

at::Tensor AggregatorImpl::injection(int64_t site, const at::Tensor& z_geo, const at::Tensor& pose_encoding,
                                     int64_t batch, int64_t views) {
  auto* adapter = camera_adapters[site]->as<torch::nn::LinearImpl>();
  at::Tensor z;
  if (options_.prior == PriorType::kDecoupled) {
    z = z_geo;
  } else if (pose_encoding.defined()) {
    z = pose_embeddings[site]->as<torch::nn::LinearImpl>()->forward(pose_encoding);
  }
  if (!z.defined()) z = at::zeros({batch, views, options_.embed_dim}, camera_token.options());
  return adapter->forward(z).reshape({batch * views, options_.embed_dim});
}

BlockImpl& AggregatorImpl::block_at(size_t layer, BlockKind kind) {
  const torch::nn::ModuleDict& group = kind == BlockKind::kFrame      ? frame_blocks
                                       : kind == BlockKind::kTemporal ? temporal_blocks
                                       : kind == BlockKind::kRigFrame ? rig_frame_blocks
                                                                      : global_blocks;
  return *group->operator[](std::to_string(layer))->as<BlockImpl>();
}

at::Tensor AggregatorImpl::patch_tokens(const at::Tensor& images) {
  const int64_t b = images.size(0), s = images.size(1), h = images.size(3), w = images.size(4);
  // ImageNet normalisation, then the (frozen) DINOv2 patch tokens.
  // Built from at::full so that a TorchScript trace records the constants (at::tensor's host copy is
  // not a traced op).
  const auto channel_constants = [&](const double* values) {
    return at::cat({at::full({1, 1, 1, 1, 1}, values[0], images.options()), at::full({1, 1, 1, 1, 1}, values[1], images.options()),
                    at::full({1, 1, 1, 1, 1}, values[2], images.options())},
                   2);
  };
  TRIG_PART("dino");
  const auto mean = channel_constants(kMean);
  const auto std = channel_constants(kStd);
  return patch_embed->forward(((images - mean) / std).reshape({b * s, 3, h, w}));
}

AggregatorOutput AggregatorImpl::forward(const at::Tensor& images, int64_t frames, const at::Tensor& pose_encoding,
                                         const at::Tensor& prior_keep, const std::vector<int64_t>& keep_layers,
                                         const at::Tensor& traj_keep) {
  TORCH_CHECK(images.dim() == 5 && images.size(2) == 3, "Aggregator: images must be [B,S,3,H,W], got ", images.sizes());
  const int64_t b = images.size(0), s = images.size(1), h = images.size(3), w = images.size(4);
  TORCH_CHECK(frames >= 1 && s % frames == 0, "Aggregator: ", s, " views are not a whole number of ", frames, " frames");
  const int64_t t = frames, c = s / frames;
  const int64_t d = options_.embed_dim;
  const int64_t hp = h / options_.patch_size, wp = w / options_.patch_size;

  const auto patches = patch_tokens(images);  // [B·S, P, D]
  TRIG_PART("aggregator");

  // The prior: z_geo [B,S,D] (decoupled) or the raw encodings (entangled); dropped clips get zeros.
  at::Tensor z_geo, enc = pose_encoding;
  if (options_.prior != PriorType::kNone && pose_encoding.defined()) {
    TORCH_CHECK(pose_encoding.sizes() == at::IntArrayRef({b, s, 9}), "Aggregator: pose_encoding must be [B,S,9] = [", b,
                ",", s, ",9], got ", pose_encoding.sizes());
    if (prior_keep.defined()) enc = pose_encoding * prior_keep.view({b, 1, 1}).to(pose_encoding.scalar_type());
    if (options_.prior == PriorType::kDecoupled) {
      const auto e = enc.to(camera_token.scalar_type()).view({b, t, c, 9});
      auto z_traj = traj_encoder->forward(e.select(2, 0)).unsqueeze(2);  // reference camera over time [B,T,1,D]
      if (traj_keep.defined()) z_traj = z_traj * rig_only_trajectory_mask(traj_keep, t).to(z_traj.scalar_type());
      const auto z_rig = rig_encoder->forward(e.select(1, 0)).unsqueeze(1);  // each camera at t = 0 [B,1,C,D]
      z_geo = (z_traj + z_rig).reshape({b, s, d});
      if (prior_keep.defined()) z_geo = z_geo * prior_keep.view({b, 1, 1}).to(z_geo.scalar_type());
    } else {
      TORCH_CHECK(!traj_keep.defined(), "Aggregator: dropping only the trajectory needs the decoupled prior");
    }
    enc = enc.to(camera_token.scalar_type());
  } else {
    enc = at::Tensor();
  }
  auto camera = expand_special(camera_token, b, s).to(patches.scalar_type());  // [B·S,1,D]
  if (num_sites_ > 0) camera = camera + injection(0, z_geo, enc, b, s).unsqueeze(1);
  const auto registers = expand_special(register_token, b, s).to(patches.scalar_type());
  auto tokens = at::cat({camera, registers, patches}, 1);  // [B·S, P', D]
  const auto pos = patch_positions(b * s, hp, wp, 1 + options_.num_register_tokens, images.device());

  const auto causal = options_.causal;
  return run_layers(tokens, z_geo, enc, b, s, keep_layers, [&](size_t l, size_t, BlockKind kind, const at::Tensor& x) {
    auto* blk = &block_at(l, kind);
    if (options_.checkpoint_activations && is_training() && at::GradMode::is_enabled() && x.requires_grad()) {
      return checkpoint([blk, kind, b, t, causal](const std::vector<at::Tensor>& in) {
               return std::vector<at::Tensor>{run_block(*blk, kind, in[0], in[1], b, t, causal)};
             }, {x, pos})[0];
    }
    return run_block(*blk, kind, x, pos, b, t, causal);
  });
}

AggregatorOutput AggregatorImpl::run_layers(at::Tensor tokens, const at::Tensor& z_geo, const at::Tensor& enc, int64_t b,
                                            int64_t views, const std::vector<int64_t>& keep_layers, const LayerRunner& run) {
  const int64_t pp = tokens.size(1), d = options_.embed_dim;
  std::vector<bool> keep(schedule_.size(), keep_layers.empty());
  for (int64_t l : keep_layers) {
    TORCH_CHECK(l >= 0 && l < static_cast<int64_t>(keep.size()), "Aggregator: layer ", l, " does not exist");
    keep[l] = true;
  }
  AggregatorOutput out;
  out.patch_start_idx = 1 + options_.num_register_tokens;
  out.layers.resize(schedule_.size());
  int64_t site = 1;  // site 0 is the input camera token
  for (size_t l = 0; l < schedule_.size(); ++l) {
    at::Tensor first_frame;
    for (size_t i = 0; i < schedule_[l].size(); ++i) {
      const auto kind = schedule_[l][i];
      tokens = run(l, i, kind, tokens);
      if (kind == BlockKind::kFrame || kind == BlockKind::kRigFrame) {
        // OmniVGGT's injection after every frame-attention block, into the camera token only.
        if (num_sites_ > 0) {
          const auto inj = injection(site++, z_geo, enc, b, views);
          tokens = at::cat({tokens.narrow(1, 0, 1) + inj.unsqueeze(1), tokens.narrow(1, 1, pp - 1)}, 1);
        }
        if (!first_frame.defined()) first_frame = tokens;
      }
    }
    if (keep[l]) out.layers[l] = at::cat({first_frame, tokens}, -1).view({b, views, pp, 2 * d});
  }
  return out;
}

AggregatorStreamState AggregatorImpl::begin_stream(int64_t batch, int64_t cameras, int64_t height, int64_t width,
                                                   const at::TensorOptions& options) const {
  TORCH_CHECK(options_.causal.enabled, "Aggregator: the step path needs the causal mode (model.causal.enabled)");
  TORCH_CHECK(batch >= 1 && cameras >= 1 && height % options_.patch_size == 0 && width % options_.patch_size == 0,
              "Aggregator: a stream needs batch, cameras >= 1 and a size that is a multiple of ", options_.patch_size,
              ", got ", batch, ", ", cameras, ", ", height, "x", width);
  AggregatorStreamState st;
  st.batch = batch;
  st.cameras = cameras;
  st.height = height;
  st.width = width;
  const int64_t pp = 1 + options_.num_register_tokens + (height / options_.patch_size) * (width / options_.patch_size);
  const int64_t heads = options_.num_heads, hd = options_.embed_dim / options_.num_heads;
  const auto& causal = options_.causal;
  st.rings.resize(schedule_.size());
  for (size_t l = 0; l < schedule_.size(); ++l) {
    for (auto kind : schedule_[l]) {
      if (kind == BlockKind::kTemporal) {
        st.rings[l].emplace_back(batch * cameras, heads, pp, hd, causal.band(pp), options);
      } else if (kind == BlockKind::kGlobal && causal.rig_window) {
        st.rings[l].emplace_back(batch, heads, cameras * pp, hd, causal.band(cameras * pp), options);
      } else {
        st.rings[l].emplace_back();
      }
    }
  }
  return st;
}

AggregatorOutput AggregatorImpl::step(const at::Tensor& images, AggregatorStreamState& state, const at::Tensor& pose_encoding,
                                      const at::Tensor& traj_keep, const std::vector<int64_t>& keep_layers) {
  TORCH_CHECK(options_.causal.enabled, "Aggregator: the step path needs the causal mode (model.causal.enabled)");
  const int64_t b = state.batch, c = state.cameras, d = options_.embed_dim;
  TORCH_CHECK(images.dim() == 5 && images.sizes() == at::IntArrayRef({b, c, 3, state.height, state.width}),
              "Aggregator::step: expected images [", b, ",", c, ",3,", state.height, ",", state.width, "] for this stream, got ",
              images.sizes());
  const int64_t t = state.timestamps;
  const int64_t hp = state.height / options_.patch_size, wp = state.width / options_.patch_size;
  const bool has_prior = options_.prior != PriorType::kNone && pose_encoding.defined();
  TORCH_CHECK(state.prior < 0 || state.prior == (has_prior ? 1 : 0), "Aggregator::step: timestamp ", t,
              has_prior ? " has a prior but the stream began without one" : " has no prior but the stream began with one");
  state.prior = has_prior ? 1 : 0;

  const auto patches = patch_tokens(images);  // [B·C, P, D]
  TRIG_PART("aggregator");
  at::Tensor z_geo, enc;
  if (has_prior) {
    TORCH_CHECK(pose_encoding.sizes() == at::IntArrayRef({b, c, 9}), "Aggregator::step: pose_encoding must be [", b, ",", c,
                ",9], got ", pose_encoding.sizes());
    enc = pose_encoding.to(camera_token.scalar_type());
    if (options_.prior == PriorType::kDecoupled) {
      // The rig part is read at the anchor (t = 0) and kept; the trajectory part is this timestamp's.
      if (t == 0) state.z_rig = rig_encoder->forward(enc).unsqueeze(1);  // [B,1,C,D]
      auto z_traj = traj_encoder->forward(enc.select(1, 0)).view({b, 1, 1, d});
      // The anchor's trajectory is the identity by definition, so a rig-only stream keeps it (as the batch does).
      if (traj_keep.defined() && t > 0) z_traj = z_traj * traj_keep.view({b, 1, 1, 1}).to(z_traj.scalar_type());
      z_geo = (z_traj + state.z_rig).reshape({b, c, d});
    } else {
      TORCH_CHECK(!traj_keep.defined(), "Aggregator: dropping only the trajectory needs the decoupled prior");
    }
  }
  // The reference tokens go to view (anchor, camera 0) only, as expand_special does in the batch.
  const auto special = [&](const at::Tensor& token) {
    const int64_t n = token.size(2);
    const auto x = t == 0 ? expand_special(token, b, c) : token.narrow(1, 1, 1).expand({b, c, n, d}).reshape({b * c, n, d});
    return x.to(patches.scalar_type());
  };
  auto camera = special(camera_token);
  if (num_sites_ > 0) camera = camera + injection(0, z_geo, enc, b, c).unsqueeze(1);
  auto tokens = at::cat({camera, special(register_token), patches}, 1);  // [B·C, P', D]
  const int64_t pp = tokens.size(1);
  const auto pos = patch_positions(b * c, hp, wp, 1 + options_.num_register_tokens, images.device());
  const auto pos_rig = pos.reshape({b, c * pp, 2});
  auto out = run_layers(tokens, z_geo, enc, b, c, keep_layers, [&](size_t l, size_t i, BlockKind kind, const at::Tensor& x) {
    auto& blk = block_at(l, kind);
    auto& ring = state.rings[l][i];
    if (kind == BlockKind::kTemporal) return blk.step(x, pos, ring, t);  // [B·C, P', D]: one sequence per camera
    if (kind == BlockKind::kGlobal) {
      const auto y = x.reshape({b, c * pp, d});
      return (ring.defined() ? blk.step(y, pos_rig, ring, t) : blk.forward(y, pos_rig)).reshape({b * c, pp, d});
    }
    return blk.forward(x, pos);
  });
  ++state.timestamps;
  return out;
}

}  // namespace trig::model
