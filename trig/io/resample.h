#pragma once
// Antialiased bicubic resampling of 8/16-bit interleaved pixels straight to the model's float planes.
// It is the operator of at::_upsample_bicubic2d_aa (PIL's filter, a = −0.5, align_corners = false,
// support 2·scale when shrinking) applied to the image divided by 255 (65535), computed in one
// vertical and one horizontal pass in float, row by row, without a float copy of the source
// (DESIGN §5.4; the loaders' fast path, docs/benchmarks.md "Data loading").

#include <ATen/core/Tensor.h>

#include <cstdint>

namespace trig::io {

struct PixelSource {
  const void* data = nullptr;  // row-major, channels interleaved
  int64_t width = 0, height = 0;
  int64_t row_stride = 0;  // elements (uint8 or uint16) from one row to the next; 0 = width·channels
  int channels = 3;        // 1 (grey, replicated to RGB), 3, or 4 (the 4th is ignored)
  bool bgr = true;         // channel order of 3/4-channel data (OpenCV decodes BGR)
  bool sixteen = false;    // uint16 samples, else uint8
  // How many source pixels map onto the output, per axis (0 = width / height). A JPEG decoded at DCT
  // scale 1/d covers native/d pixels while holding ceil(native/d): the extent keeps the geometry of
  // the native image and the weights never read past the decoded pixels.
  double extent_x = 0, extent_y = 0;
};

// -> [3,out_height,out_width] float32 RGB in [0,1] (clamped).
at::Tensor resample_bicubic_aa(const PixelSource& source, int64_t out_height, int64_t out_width);
// The same from a contiguous uint8 [H,W,3] BGR tensor (as the readers undistort them).
at::Tensor resample_bicubic_aa(const at::Tensor& hwc_bgr, int64_t out_height, int64_t out_width);

}  // namespace trig::io
