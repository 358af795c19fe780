#pragma once
// Images to model input (DESIGN §5.4): resize so that the width becomes 518 keeping the aspect,
// round the height to the nearest multiple of 14 (16:9 gives 518×294), then centre-crop or pad to
// the configured height so that all cameras of a clip share one size. The intrinsics follow every
// step; depth is resized by keeping the nearest valid value per target pixel (DESIGN §5.3), never
// interpolating across holes.
//
// Pixel convention (as trig/geometry/camera.h): pixel (u, v) back-projects through
// x = (u − c_x)/f_x. A resize by s maps pixel edges to edges (align_corners = false), hence
// f' = s·f and c' = s·(c + ½) − ½; a crop of o pixels gives c' = c − o, a pad of p gives c' = c + p.

#include <ATen/ATen.h>
#include <Eigen/Core>

#include <cstdint>
#include <utility>

namespace trig::data {

struct ResizeOptions {
  int64_t width = 518;   // model input width
  int64_t height = 294;  // model input height after crop/pad (a multiple of the patch size)
  int64_t patch_size = 14;
  double pad_value = 1.0;  // images are padded with white, as VGGT's "pad" mode
  // Readers may decode JPEGs at DCT scale 1/2, 1/4, 1/8 when that still covers the input size
  // (io::read_image_rgb_resized): ~3× faster, within 1 8-bit level on average of the full decode.
  // false = always decode at full size.
  bool reduced_decode = true;
  template <class V>
  void visit(V&& v) {
    v("width", width);
    v("height", height);
    v("patch_size", patch_size);
    v("pad_value", pad_value);
    v("reduced_decode", reduced_decode);
  }
  void check() const;
};

struct View {
  at::Tensor image;  // [3,H,W] float [0,1]
  at::Tensor depth;  // [H,W] metres, 0 = none; undefined when absent
  Eigen::Matrix3d K;
};

// The resized height before crop/pad: round(h·W'/w / patch)·patch, halves to even (as Python).
int64_t resized_height(int64_t width, int64_t height, const ResizeOptions& options);

// Resizes one view as described above. Images use antialiased bicubic (a = −0.5, PIL-like).
View to_model_input(const at::Tensor& image, const at::Tensor& depth, const Eigen::Matrix3d& K, const ResizeOptions& options);

// The size a w×h image has after the resize step, before crop/pad: {options.width, resized_height}.
std::pair<int64_t, int64_t> resized_size(int64_t width, int64_t height, const ResizeOptions& options);

// The rest of to_model_input for an image [3,h1,w1] and depth [h1,w1] (or undefined) already resized
// to resized_size(w0, h0) from a native w0×h0 view with intrinsics K: scales K, then crops or pads.
// The readers' fast path (GridScene::model_view) resizes while decoding and finishes here.
View finish_model_input(at::Tensor image, at::Tensor depth, const Eigen::Matrix3d& K, int64_t w0, int64_t h0,
                        const ResizeOptions& options);

// Depth [H,W] -> [h,w]: each target pixel keeps the nearest (smallest) valid source depth that falls
// inside it; pixels without one sample their nearest source pixel (0 stays 0).
at::Tensor resize_depth_nearest_valid(const at::Tensor& depth, int64_t height, int64_t width);

// K after resizing an image from (w0,h0) to (w1,h1).
Eigen::Matrix3d scale_intrinsics(const Eigen::Matrix3d& K, int64_t w0, int64_t h0, int64_t w1, int64_t h1);

struct ColorJitterOptions {
  double probability = 0.0;  // per clip
  double brightness = 0.3, contrast = 0.3, saturation = 0.3;
  template <class V>
  void visit(V&& v) {
    v("probability", probability);
    v("brightness", brightness);
    v("contrast", contrast);
    v("saturation", saturation);
  }
};

// Applies one random brightness / contrast / saturation change to all images of a clip
// ([...,3,H,W] in [0,1]), drawn from `generator`; returns the images unchanged with probability
// 1 − options.probability.
at::Tensor color_jitter(const at::Tensor& images, const ColorJitterOptions& options, at::Generator generator);

}  // namespace trig::data
