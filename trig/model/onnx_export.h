#pragma once
// ONNX export (DESIGN §7b `trig_export --format onnx`; docs/export.md): the model's own modules write
// an ONNX graph (opset 17, Debian's libonnx 1.12 protobuf classes) at one fixed clip size, without
// TorchScript or Python. Each module's forward is mirrored op for op by an emitter in
// onnx_export.cpp; the tests run the file in ONNX Runtime against the native model and the golden
// outputs, so an emitter that drifts from its module fails there.
//
// Graph inputs and outputs (the names of the prediction files and the golden outputs; shapes fixed
// at export, S = T·C views time-major, s = t·C + c):
//   images             [1, S, 3, H, W] float32 in [0, 1]
//   cam_from_ref       [1, S, 4, 4] float32 metres, view 0 = identity   (with_prior)
//   intrinsics         [1, S, 3, 3] float32 pixels of the H×W input     (with_prior)
//   pose_enc           [1, S, 9]  absT_quaR_FoV of the last camera-head iteration (camera head)
//   depth, depth_conf  [1, S, H, W, 1], [1, S, H, W]                     (depth head)
//   world_points, world_points_conf [1, S, H, W, 3], [1, S, H, W]        (point head)
//   scale              [1] the clip scale s (with_prior; metric = depth·s, world_points·s, pose_enc[0:3]·s)
// What is folded into constants: the DINOv2 position embedding resampled to H×W, the RoPE tables of
// every attention layout, the DPT heads' UV embeddings, the camera and register tokens and the first
// camera-head iteration's modulation. Attention is MatMul/Softmax/MatMul; LayerNorm is the native
// LayerNormalization; GELU is the erf form (opset 17 has no Gelu op).

#include <cstdint>
#include <filesystem>
#include <string>

#include "trig/model/export.h"

namespace trig::model {

// ONNX's protobuf limit: a file holds at most 2 GiB; larger weights go to external data.
inline constexpr int64_t kOnnxProtobufLimit = int64_t{2} << 30;

struct OnnxExportOptions {
  bool fp16 = false;  // float16 weights and activations; LayerNorm, softmax and the heads' activations in float32
  // Weights to a side file `<output>.data` (ONNX external data): "auto" when they exceed what one
  // protobuf file may hold, "always", or "never" (then a model over the limit is an error).
  std::string external_data = "auto";
  // Attention in query chunks of this many rows, each MatMul → Softmax → MatMul over all keys and the
  // chunks concatenated: the same rows as the plain form, with scores of [B,H,rows,N] at a time
  // instead of [B,H,N,N], so that the memory is linear in N (docs/export.md, "Attention at the paper's
  // size"). 0 = the plain form always; -1 (auto) = chunks wherever a layer's plain scores would exceed
  // 256 MiB, of as many rows as fit in 64 MiB.
  int64_t attention_chunk = -1;
};

struct OnnxExportSummary {
  int64_t nodes = 0;
  int64_t initializers = 0;
  int64_t weight_bytes = 0;        // all initializers
  bool external = false;           // weights in `data_file`
  std::filesystem::path data_file;  // empty without external data
  int64_t file_bytes = 0;          // the .onnx file itself
  int64_t chunked_attention_layers = 0;  // attention layers written in query chunks
  int64_t uv_tables = 0;           // the DPT heads' UV position tables stored (each shape once, shared by the heads)
};

// Whether weights of `weight_bytes` must go to external data (with headroom for the graph itself).
bool onnx_needs_external_data(int64_t weight_bytes);

// Writes `model` (put in eval mode) as an ONNX file at `output` (its folder must exist). Throws
// trig::Error for what the exporter does not support (the causal mode, a missing output folder,
// sizes that are not multiples of the patch size).
OnnxExportSummary export_onnx(TrigModelImpl& model, const ExportSpec& spec, const std::filesystem::path& output,
                              const OnnxExportOptions& options = {});

// ONNX's own checker and strict shape inference on a written file (external data included); the
// inferred shapes of the graph outputs must equal the declared ones. Throws trig::Error naming the
// file and the problem.
void check_onnx(const std::filesystem::path& path);

}  // namespace trig::model
