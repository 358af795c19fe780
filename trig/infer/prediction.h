#pragma once
// One clip's predictions (DESIGN §7's on-disk format): what the prediction paths of trig/infer give
// and trig/eval scores. One safetensors file per clip, `<scene>/clip_<k>.safetensors`.

#include <ATen/ATen.h>

#include <filesystem>

namespace trig::infer {

struct ClipPrediction {
  at::Tensor frame_index;   // [T] int64, indices into the scene's frames
  at::Tensor depth;         // [T,C,H,W] metres, camera z
  at::Tensor points;        // [T,C,H,W,3] metres, clip reference camera frame
  at::Tensor cam_from_ref;  // [T,C,4,4]
  at::Tensor depth_conf, points_conf;  // optional [T,C,H,W]
};

// Reads <file> (trig::Error naming the file for a file that is not safetensors, a missing tensor or a
// wrong shape; non-finite values are not checked here — eval::evaluate_clip reports them as a NaN clip).
ClipPrediction read_prediction(const std::filesystem::path& file);
void write_prediction(const std::filesystem::path& file, const ClipPrediction& prediction);

}  // namespace trig::infer
