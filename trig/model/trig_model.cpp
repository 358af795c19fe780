#include "trig/model/trig_model.h"
#include "trig/core/profiling.h"

#include <ATen/ATen.h>

#include <algorithm>

#include "trig/core/config.h"
#include "trig/core/compat.h"
#include "trig/core/error.h"
#include "trig/core/runtime.h"

namespace trig::model {

void ModelOptions::check() const {
  TRIG_CHECK(patch_size > 0 && img_size % patch_size == 0, "", "img_size", "must be a multiple of patch_size (",
             patch_size, "), got ", img_size);
  TRIG_CHECK(embed_dim > 0 && num_heads > 0 && embed_dim % num_heads == 0, "", "num_heads", "embed_dim ", embed_dim,
             " must be divisible by num_heads ", num_heads);
  TRIG_CHECK(embed_dim % num_heads == 0 && (embed_dim / num_heads) % 4 == 0, "", "num_heads",
             "2-D RoPE needs a head dim divisible by 4, got ", embed_dim / num_heads);
  TRIG_CHECK(depth > 0, "", "depth", "must be > 0, got ", depth);
  TRIG_CHECK(backbone.depth > 0, "", "backbone.depth", "must be > 0, got ", backbone.depth);
  TRIG_CHECK(backbone.num_heads > 0 && embed_dim % backbone.num_heads == 0, "", "backbone.num_heads",
             "embed_dim must be divisible by it, got ", backbone.num_heads);
  // Unsigned: 2·embed_dim may not fit int64 (embed_dim > 0 is checked above).
  const uint64_t camera_dim = static_cast<uint64_t>(embed_dim) * 2;
  TRIG_CHECK(camera_head.num_heads > 0 && camera_dim % static_cast<uint64_t>(camera_head.num_heads) == 0, "",
             "camera_head.num_heads", "2·embed_dim (", camera_dim, ") must be divisible by it, got ",
             camera_head.num_heads);
  TRIG_CHECK(camera_head.iterations >= 1, "", "camera_head.iterations", "must be >= 1");
  check_choice(schedule, {"trig", "vggt", "no_rig", "frame_only", "global_only", "rig3"}, "schedule");
  if (schedule == "trig" || schedule == "rig3" || schedule == "global_only") {
    const std::vector<int64_t> defaults = schedule == "rig3" ? std::vector<int64_t>{0, 11, 23}
                                                             : std::vector<int64_t>{0, 4, 11, 17, 23};
    for (int64_t l : rig_layers.empty() ? defaults : rig_layers) {
      TRIG_CHECK(l >= 0 && l < depth, "", "rig_layers", "layer ", l, " is outside the ", depth, "-layer aggregator");
    }
  }
  TRIG_CHECK(dpt.out_channels.size() == 4 && dpt.layers.size() == 4, "", "dpt", "out_channels and layers need 4 entries");
  for (int64_t l : dpt.layers) {
    TRIG_CHECK(l >= 0 && l < depth, "", "dpt.layers", "layer ", l, " is outside the ", depth, "-layer aggregator");
  }
  check_choice(prior.type, {"decoupled", "entangled", "none"}, "prior.type");
  TRIG_CHECK(prior.dropout >= 0 && prior.dropout <= 1, "", "prior.dropout", "must be in [0, 1], got ", prior.dropout);
  check_choice(prior.scale, {"clip", "rig"}, "prior.scale");
  TRIG_CHECK(prior.traj_dropout >= 0 && prior.traj_dropout <= 1, "", "prior.traj_dropout", "must be in [0, 1], got ",
             prior.traj_dropout);
  if (prior.traj_dropout > 0) {
    TRIG_CHECK(prior.type == "decoupled", "", "prior.traj_dropout",
               "drops the trajectory part of the decoupled prior; prior.type is '", prior.type, "'");
    // The clip scale is the mean distance of all views: it would carry the ego motion the dropout hides.
    TRIG_CHECK(prior.scale == "rig", "", "prior.traj_dropout", "needs prior.scale: rig (the clip scale reads the trajectory)");
  }
  TRIG_CHECK(causal.window >= 0, "", "causal.window", "must be >= 0 (K, the timestamps kept before the current one), got ",
             causal.window);
  check_choice(causal.rig_scope, {"window", "timestamp"}, "causal.rig_scope");
  if (causal.enabled && prior.type != "none") {
    // The clip scale averages over every view of the clip, future ones included.
    TRIG_CHECK(prior.scale == "rig", "", "prior.scale",
               "must be rig in causal mode (the clip scale reads future timestamps), got '", prior.scale, "'");
  }
  check_choice(attention, {"auto", "sdpa", "chunked", "materialized"}, "attention");
  TRIG_CHECK(attention_chunk_mb > 0, "", "attention_chunk_mb", "must be > 0");
}

AttentionKernel parse_attention_kernel(const std::string& name) {
  check_choice(name, {"auto", "sdpa", "chunked", "materialized"}, "attention");
  if (name == "sdpa") {
    TRIG_CHECK(compat::kHasScaledDotProductAttention, "", "attention",
               "'sdpa' needs LibTorch >= 2.0 (this build has ", TORCH_VERSION, "); use 'auto' or 'chunked'");
    return AttentionKernel::kSdpa;
  }
  if (name == "chunked") return AttentionKernel::kChunked;
  if (name == "materialized") return AttentionKernel::kMaterialized;
  return AttentionKernel::kAuto;
}

// A head the model does not have gives an undefined tensor here too, for the caller to name.
at::Tensor ModelOutputs::metric_depth() const {
  return depth.defined() ? depth * scale.view({-1, 1, 1, 1, 1}) : at::Tensor();
}
at::Tensor ModelOutputs::metric_world_points() const {
  return world_points.defined() ? world_points * scale.view({-1, 1, 1, 1, 1}) : at::Tensor();
}
at::Tensor ModelOutputs::metric_pose_enc() const {
  if (!pose_enc.defined()) return {};
  auto out = pose_enc.clone();
  out.narrow(-1, 0, 3).mul_(scale.view({-1, 1, 1}));
  return out;
}

TrigModelImpl::TrigModelImpl(const ModelOptions& o) : options_(o) {
  o.check();
  set_attention_chunk_bytes(o.attention_chunk_mb << 20);
  const auto kernel = parse_attention_kernel(o.attention);
  AggregatorOptions ao;
  ao.img_size = o.img_size;
  ao.patch_size = o.patch_size;
  ao.embed_dim = o.embed_dim;
  ao.depth = o.depth;
  ao.num_heads = o.num_heads;
  ao.mlp_ratio = o.mlp_ratio;
  ao.num_register_tokens = o.num_register_tokens;
  ao.qk_norm = o.qk_norm;
  ao.rope_frequency = o.rope_frequency;
  ao.init_values = o.init_values;
  ao.schedule = o.schedule;
  ao.rig_layers = o.rig_layers;
  ao.prior = parse_prior_type(o.prior.type);
  ao.kernel = kernel;
  ao.checkpoint_activations = o.checkpoint_activations;
  ao.causal = o.causal.mode();
  ao.dino.img_size = o.img_size;
  ao.dino.patch_size = o.patch_size;
  ao.dino.embed_dim = o.embed_dim;
  ao.dino.depth = o.backbone.depth;
  ao.dino.num_heads = o.backbone.num_heads;
  ao.dino.mlp_ratio = o.backbone.mlp_ratio;
  ao.dino.num_register_tokens = o.backbone.num_register_tokens;
  ao.dino.kernel = kernel;
  aggregator = register_module("aggregator", Aggregator(ao));
  if (o.backbone.frozen) {
    for (auto& p : aggregator->patch_embed->parameters()) p.set_requires_grad(false);
  }
  if (o.camera_head.enabled) {
    CameraHeadOptions co;
    co.dim_in = 2 * o.embed_dim;
    co.trunk_depth = o.camera_head.trunk_depth;
    co.num_heads = o.camera_head.num_heads;
    co.mlp_ratio = o.camera_head.mlp_ratio;
    co.init_values = o.init_values;
    camera_head = register_module("camera_head", CameraHead(co));
  }
  DptHeadOptions dpt;
  dpt.dim_in = 2 * o.embed_dim;
  dpt.patch_size = o.patch_size;
  dpt.features = o.dpt.features;
  dpt.out_channels = o.dpt.out_channels;
  dpt.intermediate_layer_idx = o.dpt.layers;
  dpt.frames_chunk_size = o.dpt.frames_chunk_size;
  dpt.channels_last = o.dpt.channels_last;
  dpt.winograd = o.dpt.winograd;
  dpt.checkpoint_activations = o.checkpoint_activations;
  if (o.dpt.points) {
    auto p = dpt;
    p.output_dim = 4;
    p.activation = HeadActivation::kInvLog;
    point_head = register_module("point_head", DptHead(p));
  }
  if (o.dpt.depth) {
    auto d = dpt;
    d.output_dim = 2;
    d.activation = HeadActivation::kExp;
    depth_head = register_module("depth_head", DptHead(d));
  }
}

std::vector<int64_t> TrigModelImpl::kept_layers(bool keep_all_layers) const {
  if (keep_all_layers) return {};
  auto keep = options_.dpt.layers;
  keep.push_back(options_.depth - 1);
  return keep;
}

void TrigModelImpl::run_heads(ModelOutputs& out, AggregatorOutput& agg, int64_t h, int64_t w, bool keep_all_layers,
                              const std::function<std::vector<at::Tensor>(const at::Tensor&)>& camera) {
  if (!camera_head.is_empty()) {
    TRIG_PART("camera_head");
    out.pose_enc_list = camera(agg.layers.back());
    out.pose_enc = out.pose_enc_list.back();
  }
  if (!depth_head.is_empty()) {
    TRIG_PART("depth_head");
    std::tie(out.depth, out.depth_conf) = depth_head->forward(agg.layers, h, w, agg.patch_start_idx);
  }
  if (!point_head.is_empty()) {
    TRIG_PART("point_head");
    std::tie(out.world_points, out.world_points_conf) = point_head->forward(agg.layers, h, w, agg.patch_start_idx);
  }
  if (keep_all_layers) out.aggregator_layers = std::move(agg.layers);
}

namespace {

void check_rig_only(const ModelOptions& o) {
  TRIG_CHECK(o.prior.type == "decoupled", "", "--prior rig",
             "the rig-only prior needs the decoupled prior (model.prior.type: decoupled), this model has '", o.prior.type, "'");
  TRIG_CHECK(o.prior.scale == "rig", "", "--prior rig",
             "the rig-only prior needs model.prior.scale: rig (the clip scale reads the trajectory)");
}

}  // namespace

ModelOutputs TrigModelImpl::forward(const at::Tensor& images_in, int64_t frames, const std::optional<PriorInputs>& prior,
                                    bool keep_all_layers) {
  const auto images = images_in.dim() == 4 ? images_in.unsqueeze(0) : images_in;
  TORCH_CHECK(images.dim() == 5 && images.size(2) == 3, "TrigModel: images must be [B,S,3,H,W], got ", images_in.sizes());
  const int64_t b = images.size(0), h = images.size(3), w = images.size(4);
  ModelOutputs out;
  out.scale = at::ones({b}, images.options());

  at::Tensor pose_encoding, keep, traj_keep;
  if (prior && prior->cam_from_ref.defined() && options_.prior.type != "none") {
    TORCH_CHECK(frames > 0 && images.size(1) % frames == 0, "TrigModel: ", images.size(1), " views are not ", frames, " whole frames");
    const int64_t cameras = images.size(1) / frames;
    TRIG_CHECK(!options_.causal.enabled || cameras >= 2, "", "model.causal",
               "a prior in causal mode needs >= 2 cameras (the rig scale; one camera's scale would read the future)");
    const auto prepared = prepare_prior(prior->cam_from_ref.to(images.options()), prior->intrinsics.to(images.options()), h, w,
                                        cameras, options_.prior.scale);
    pose_encoding = prepared.pose_encoding;
    out.scale = prepared.scale;
    out.metric = true;
    if (!prior->trajectory) {
      check_rig_only(options_);
      traj_keep = at::zeros({b}, at::TensorOptions().dtype(at::kBool).device(images.device()));
    }
    if (is_training() && options_.prior.dropout > 0) {
      keep = sample_prior_keep_mask(b, options_.prior.dropout).to(images.device());
      // A clip whose prior was dropped is in normalised units.
      out.scale = at::where(keep, out.scale, at::ones_like(out.scale));
    }
    if (is_training() && options_.prior.traj_dropout > 0) {
      const auto tk = sample_prior_keep_mask(b, options_.prior.traj_dropout).to(images.device());
      traj_keep = traj_keep.defined() ? (traj_keep & tk) : tk;
    }
  }

  auto agg = aggregator->forward(images, frames, pose_encoding, keep, kept_layers(keep_all_layers), traj_keep);
  const int64_t cameras = images.size(1) / frames;
  const auto band = options_.causal.mode().band(cameras);
  run_heads(out, agg, h, w, keep_all_layers,
            [&](const at::Tensor& x) { return camera_head->forward(x, options_.camera_head.iterations, band); });
  return out;
}

StreamState TrigModelImpl::begin_stream(int64_t batch, int64_t cameras, int64_t height, int64_t width) {
  TRIG_CHECK(options_.causal.enabled, "", "model.causal.enabled",
             "the step path (a causal stream) needs a causal model; this one is not (model.causal.enabled: false)");
  auto options = aggregator->camera_token.options();
  // Under CUDA autocast the keys and values come out in the autocast dtype (bf16): rings of that dtype
  // hold them in half the bytes of float32 rings.
  const auto cache_options =
      options.device().is_cuda() && compat::cuda_autocast_enabled() ? options.dtype(compat::cuda_autocast_dtype()) : options;
  auto allocate = [&](const at::TensorOptions& o) {
    StreamState st;
    st.aggregator = aggregator->begin_stream(batch, cameras, height, width, o);
    if (!camera_head.is_empty())
      st.camera = camera_head->begin_stream(batch, cameras, options_.causal.mode().band(cameras), options_.camera_head.iterations, o);
    return st;
  };
  // K + 2 slots per attention block are preallocated: a window that would not fit in this machine's
  // memory (a typo in model.causal.window) is refused before anything is allocated (meta tensors).
  const int64_t bytes = allocate(cache_options.device(at::kMeta)).cache_bytes();
  const int64_t physical = physical_memory_bytes();
  TRIG_CHECK(physical <= 0 || bytes <= physical / 2, "", "model.causal.window",
             "K = ", options_.causal.window, " would preallocate ", bytes / 1048576, " MiB of key/value cache for ", cameras,
             " cameras at ", height, "x", width, ", more than half of this machine's ", physical / 1048576,
             " MiB: lower model.causal.window");
  StreamState st = allocate(cache_options);
  st.scale = at::ones({batch}, options);
  return st;
}

ModelOutputs TrigModelImpl::step(const at::Tensor& images_in, StreamState& state, const std::optional<PriorInputs>& prior,
                                 bool keep_all_layers) {
  const auto images = images_in.dim() == 4 ? images_in.unsqueeze(0) : images_in;
  TORCH_CHECK(images.dim() == 5 && images.size(2) == 3, "TrigModel::step: images must be [B,C,3,H,W], got ", images_in.sizes());
  const int64_t b = images.size(0), c = images.size(1), h = images.size(3), w = images.size(4);
  const int64_t t = state.timestamps();
  ModelOutputs out;
  at::Tensor pose_encoding, traj_keep;
  if (prior && prior->cam_from_ref.defined() && options_.prior.type != "none") {
    TRIG_CHECK(c >= 2, "", "model.causal",
               "a prior in causal mode needs >= 2 cameras (the rig scale; one camera's scale would read the future)");
    const auto prepared = prepare_prior(prior->cam_from_ref.to(images.options()), prior->intrinsics.to(images.options()), h, w,
                                        c, options_.prior.scale, t == 0 ? at::Tensor() : state.scale);
    if (t == 0) {
      state.scale = prepared.scale;  // frame 0's rig baselines: what the batch forward's rig scale reads
      state.metric = true;
    }
    pose_encoding = prepared.pose_encoding;
    if (!prior->trajectory) {
      check_rig_only(options_);
      traj_keep = at::zeros({b}, at::TensorOptions().dtype(at::kBool).device(images.device()));
    }
  }
  out.scale = state.scale;
  out.metric = state.metric;
  auto agg = aggregator->step(images, state.aggregator, pose_encoding, traj_keep, kept_layers(keep_all_layers));
  run_heads(out, agg, h, w, keep_all_layers, [&](const at::Tensor& x) { return camera_head->step(x, state.camera); });
  return out;
}

}  // namespace trig::model
