#pragma once
// TorchScript export (DESIGN §7b trig_export): the model is traced with LibTorch's C++ tracer at one
// fixed clip size. Parameters stay module attributes (the TorchScript module mirrors the model's
// module tree, so `aggregator.frame_blocks.0.attn.qkv.weight` is an attribute path), not constants.
//
// The exported `forward`:
//   inputs   images        [1, S, 3, H, W] float32 in [0,1], S = T·C views time-major (s = t·C + c)
//            (with_prior)  cam_from_ref [1, S, 4, 4] float32 metres (view 0 = identity),
//                          intrinsics   [1, S, 3, 3] float32 pixels of the H×W input
//   returns  a tuple      (pose_enc [1,S,9] absT_quaR_FoV, depth [1,S,H,W,1] (camera z),
//                          depth_conf [1,S,H,W], world_points [1,S,H,W,3] (reference camera frame),
//                          world_points_conf [1,S,H,W], scale [1])
//   Without a prior the geometry is in the clip's normalised units and scale = 1; with a prior, the
//   metric values are depth·scale, world_points·scale and pose_enc[...,0:3]·scale (DESIGN §4.3).
//   Shapes are fixed at export.

#include <torch/csrc/jit/api/module.h>

#include <string>

#include "trig/model/trig_model.h"

namespace trig::model {

struct ExportSpec {
  int64_t frames = 1;
  int64_t cameras = 1;
  int64_t height = 294;
  int64_t width = 518;
  bool with_prior = false;
};

// Example inputs of the exported forward (random images; a forward-moving rig for the prior).
std::vector<at::Tensor> example_inputs(const ExportSpec& spec);

// Traces `model` (put in eval mode) into a TorchScript module.
torch::jit::Module export_torchscript(TrigModelImpl& model, const ExportSpec& spec);

// Runs the native model and `traced` on `inputs`; returns the largest relative difference over all
// outputs, max |a − b| / max(|b|max, tiny) per tensor.
double max_relative_difference(TrigModelImpl& model, torch::jit::Module& traced, const ExportSpec& spec,
                               const std::vector<at::Tensor>& inputs);

}  // namespace trig::model
