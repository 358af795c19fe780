#pragma once
// Model weights: the state dict, strict loading, the native safetensors format, and import of the
// public checkpoints (VGGT-1B, DINOv2 ViT-L/14-reg4, OmniVGGT) into a TRIG model (DESIGN §6).

#include <torch/nn/module.h>

#include <filesystem>
#include <map>
#include <string>

#include "trig/io/safetensors.h"  // NamedTensors

namespace trig::model {

using io::NamedTensors;

// Parameters and persistent buffers under their dotted names, in registration order.
NamedTensors state_dict(const torch::nn::Module& module);

// Copies `tensors` into the module's parameters and buffers. Strict: every missing, unexpected or
// mis-shaped key is collected and reported in one trig::Error naming `source`. Dtypes are converted.
void load_state_dict(torch::nn::Module& module, const NamedTensors& tensors, const std::string& source);

// Reads a weights file: `.safetensors` natively, `.pt` / `.pth` / `.bin` through the PyTorch
// checkpoint reader (the state dict, or its "model"/"state_dict" entry); a training checkpoint
// folder (step_XXXXXXXX/) through its model.safetensors.
NamedTensors read_weights(const std::filesystem::path& path);

// Writes the module's state dict as safetensors (atomically), with optional metadata.
void save_weights(const std::filesystem::path& path, const torch::nn::Module& module,
                  const std::map<std::string, std::string>& metadata = {});

enum class CheckpointKind { kVggt, kDinov2, kOmniVggt };
CheckpointKind parse_checkpoint_kind(const std::string& name);  // "vggt" | "dinov2" | "omnivggt"

struct ImportReport {
  int64_t loaded = 0;            // target keys filled from the checkpoint
  std::vector<std::string> initialised;  // target keys kept at their initial values (no source)
  std::vector<std::string> ignored;      // source keys not used (e.g. VGGT's track head)
};

// Maps a public checkpoint onto `model` (a TrigModel) and loads it:
//  - vggt:     heads, DINO and tokens as they are; temporal_blocks.l ← global_blocks.l and
//              rig_frame_blocks.l ← frame_blocks.l; the prior keeps its (zero-adapter) init;
//              track_head.* is ignored.
//  - dinov2:   the official DINOv2 state dict into aggregator.patch_embed.*; everything else keeps
//              its init.
//  - omnivggt: as vggt, plus aggregator.pose_embeddings / camera_adapters into the entangled prior;
//              its depth prior (depth_patch_embed, depth_placeholder) is ignored (TRIG has none).
// Strict otherwise: a source key with no place, or a shape mismatch, is an error listing all of them.
ImportReport import_checkpoint(torch::nn::Module& model, const NamedTensors& source, CheckpointKind kind,
                               const std::string& source_name);

}  // namespace trig::model
