#pragma once
// The TRIG model: DINOv2 backbone + STSA aggregator (with the pose prior) + VGGT's camera head and
// DPT depth / point heads (DESIGN §1, §6). In VGGT mode (schedule "vggt", prior "none") it is VGGT
// itself and loads the official weights unchanged.
//
// Input: images [B,S,3,H,W] in [0,1] (or [S,3,H,W]), S = T·C views time-major (s = t·C + c),
// H and W multiples of 14. Optional prior: cam_from_ref [B,S,4,4] in metres (reference = view 0) and
// intrinsics [B,S,3,3] of the H×W input.
// Outputs (VGGT's names and shapes): pose_enc [B,S,9] per camera-head iteration; depth [B,S,H,W,1]
// (camera z), depth_conf [B,S,H,W]; world_points [B,S,H,W,3] in the reference camera frame,
// world_points_conf [B,S,H,W]. These are in the clip's normalised units; with a prior, the metric
// versions are multiplied by the clip scale s (DESIGN §4.3).

#include <torch/nn/module.h>

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "trig/model/aggregator.h"
#include "trig/model/camera_head.h"
#include "trig/model/dpt_head.h"

namespace trig::model {

// The `model:` section of a config (configs/model/*.yaml).
struct ModelOptions {
  std::string name = "trig_large";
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
  std::string schedule = "trig";
  std::vector<int64_t> rig_layers;  // empty: the schedule's default ({0,4,11,17,23}; rig3: {0,11,23})

  struct Backbone {
    int64_t depth = 24;
    int64_t num_heads = 16;
    double mlp_ratio = 4.0;
    int64_t num_register_tokens = 4;
    bool frozen = true;  // the paper keeps DINOv2 frozen
    template <class V>
    void visit(V&& v) {
      v("depth", depth);
      v("num_heads", num_heads);
      v("mlp_ratio", mlp_ratio);
      v("num_register_tokens", num_register_tokens);
      v("frozen", frozen);
    }
  } backbone;

  struct Camera {
    bool enabled = true;
    int64_t trunk_depth = 4;
    int64_t num_heads = 16;
    double mlp_ratio = 4.0;
    int64_t iterations = 4;
    template <class V>
    void visit(V&& v) {
      v("enabled", enabled);
      v("trunk_depth", trunk_depth);
      v("num_heads", num_heads);
      v("mlp_ratio", mlp_ratio);
      v("iterations", iterations);
    }
  } camera_head;

  struct Dpt {
    bool depth = true;   // depth_head
    bool points = true;  // point_head
    int64_t features = 256;
    std::vector<int64_t> out_channels{256, 512, 1024, 1024};
    std::vector<int64_t> layers{4, 11, 17, 23};  // VGGT's intermediate_layer_idx
    int64_t frames_chunk_size = 8;
    bool channels_last = true;  // NHWC feature maps (DptHeadOptions::channels_last; docs/benchmarks.md)
    bool winograd = true;       // 3×3 convolutions by Winograd F(4×4, 3×3) where faster (DptHeadOptions::winograd)
    template <class V>
    void visit(V&& v) {
      v("depth", depth);
      v("points", points);
      v("features", features);
      v("out_channels", out_channels);
      v("layers", layers);
      v("frames_chunk_size", frames_chunk_size);
      v("channels_last", channels_last);
      v("winograd", winograd);
    }
  } dpt;

  struct Prior {
    std::string type = "decoupled";  // decoupled | entangled | none
    double dropout = 0.0;            // training: probability of dropping a clip's prior
    // The metric scale s the prior and the targets are divided by: "clip" (DESIGN §4.3, mean ‖centre‖
    // of all views) or "rig" (frame 0's cameras only: independent of clip length and ego speed;
    // docs/learning.md).
    std::string scale = "clip";
    // Training: probability of dropping only the trajectory part of a clip's decoupled prior (the ego
    // poses of frames 1..T−1; frame 0's is the identity by definition and stays), keeping the rig:
    // what the rig-only prior (PriorInputs::trajectory = false) runs with.
    double traj_dropout = 0.0;
    template <class V>
    void visit(V&& v) {
      v("type", type);
      v("dropout", dropout);
      v("scale", scale);
      v("traj_dropout", traj_dropout);
    }
  } prior;

  // The causal mode (DESIGN §6 "Long drives"; docs/streaming.md): Traj, Rig and camera-trunk attention
  // see the anchor timestamp + the last `window` timestamps + the current one. No new parameters.
  struct Causal {
    bool enabled = false;
    int64_t window = 8;               // K >= 0
    std::string rig_scope = "window";  // window | timestamp
    bool anchor = true;
    template <class V>
    void visit(V&& v) {
      v("enabled", enabled);
      v("window", window);
      v("rig_scope", rig_scope);
      v("anchor", anchor);
    }
    CausalMode mode() const { return {enabled, window, anchor, rig_scope == "window"}; }
  } causal;

  std::string attention = "auto";  // auto | chunked | materialized
  int64_t attention_chunk_mb = 64;
  // Training only: recompute every aggregator block and DPT frame chunk in the backward pass instead of
  // keeping their activations (the numbers do not change; memory falls, time grows by ~one forward).
  bool checkpoint_activations = false;

  template <class V>
  void visit(V&& v) {
    v("name", name);
    v("img_size", img_size);
    v("patch_size", patch_size);
    v("embed_dim", embed_dim);
    v("depth", depth);
    v("num_heads", num_heads);
    v("mlp_ratio", mlp_ratio);
    v("num_register_tokens", num_register_tokens);
    v("qk_norm", qk_norm);
    v("rope_frequency", rope_frequency);
    v("init_values", init_values);
    v("schedule", schedule);
    v("rig_layers", rig_layers);
    v("backbone", backbone);
    v("camera_head", camera_head);
    v("dpt", dpt);
    v("prior", prior);
    v("causal", causal);
    v("attention", attention);
    v("attention_chunk_mb", attention_chunk_mb);
    v("checkpoint_activations", checkpoint_activations);
  }
  void check() const;  // throws trig::Error naming the field
};

AttentionKernel parse_attention_kernel(const std::string& name);

struct PriorInputs {
  at::Tensor cam_from_ref;  // [B,S,4,4], metres, view 0 = identity
  at::Tensor intrinsics;    // [B,S,3,3]
  // false: the rig only. The ego trajectory is not read (only the views of timestamp 0 are, for the
  // rig calibration and the rig scale); the model estimates the ego motion. Decoupled prior, rig scale.
  bool trajectory = true;
};

struct ModelOutputs {
  std::vector<at::Tensor> pose_enc_list;  // per camera-head iteration, [B,S,9]
  at::Tensor pose_enc;                    // the last iteration
  at::Tensor depth, depth_conf;           // [B,S,H,W,1], [B,S,H,W]
  at::Tensor world_points, world_points_conf;  // [B,S,H,W,3], [B,S,H,W]
  std::vector<at::Tensor> aggregator_layers;   // [B,S,P',2D] per layer (only those kept)
  at::Tensor scale;    // [B] clip scale s; ones without a prior
  bool metric = false;  // true when a prior fixed the scale
  // Metric versions (× s): depth, points and pose-encoding translations.
  at::Tensor metric_depth() const;
  at::Tensor metric_world_points() const;
  at::Tensor metric_pose_enc() const;
};

// One causal stream's state for TrigModelImpl::step: every cache, preallocated by begin_stream.
struct StreamState {
  AggregatorStreamState aggregator;
  CameraHeadImpl::StreamState camera;
  at::Tensor scale;     // [B] the anchor's rig scale (set at timestamp 0; ones without a prior)
  bool metric = false;  // whether the stream has a prior (then outputs × scale are metres)
  int64_t timestamps() const { return aggregator.timestamps; }
  int64_t cache_bytes() const { return aggregator.bytes() + camera.bytes(); }
};

class TrigModelImpl : public torch::nn::Module {
 public:
  explicit TrigModelImpl(const ModelOptions& options);

  // frames = T. keep_all_layers returns every aggregator layer (parity / debugging); otherwise only
  // the layers the heads read are kept.
  ModelOutputs forward(const at::Tensor& images, int64_t frames, const std::optional<PriorInputs>& prior = std::nullopt,
                       bool keep_all_layers = false);

  // The causal step path (model.causal.enabled): a stream of `batch` drives with `cameras` views of
  // height×width each; caches in the parameters' dtype on their device.
  StreamState begin_stream(int64_t batch, int64_t cameras, int64_t height, int64_t width);
  // One timestamp: images [B,C,3,H,W] (or [C,3,H,W]); prior cam_from_ref [B,C,4,4] relative to the
  // anchor's camera 0 (the stream's first timestamp), intrinsics [B,C,3,3]. Outputs as forward's,
  // with S = C, equal to the causal batch forward's rows of this timestamp.
  ModelOutputs step(const at::Tensor& images, StreamState& state, const std::optional<PriorInputs>& prior = std::nullopt,
                    bool keep_all_layers = false);

  const ModelOptions& options() const { return options_; }

  Aggregator aggregator{nullptr};
  CameraHead camera_head{nullptr};
  DptHead depth_head{nullptr}, point_head{nullptr};

 private:
  // Camera, depth and point heads on the aggregator's layers (forward and step alike).
  void run_heads(ModelOutputs& out, AggregatorOutput& agg, int64_t height, int64_t width, bool keep_all_layers,
                 const std::function<std::vector<at::Tensor>(const at::Tensor&)>& camera);
  std::vector<int64_t> kept_layers(bool keep_all_layers) const;
  ModelOptions options_;
};
TORCH_MODULE(TrigModel);

}  // namespace trig::model
