#pragma once
// Image and depth-map files (OpenCV codecs). Tensors are CPU, channel-first, RGB:
//   image  [3,H,W] float32 in [0,1]   (DESIGN §5.1)
//   depth  [H,W]   float32 metres, 0 = invalid / no ground truth
// Depth maps are 16-bit single-channel PNGs holding round(metres * scale), scale 256 by default
// (KITTI's convention, DESIGN §5.6), so the range is [0, 65535/256 ≈ 256 m] in steps of 1/256 m.
// Every problem (missing file, undecodable bytes, unsupported pixel type, bad tensor) is a
// trig::Error naming the file.

#include <ATen/core/Tensor.h>

#include <filesystem>
#include <string>
#include <string_view>

namespace trig::io {

// Any format OpenCV decodes (PNG, JPEG, ...), 8- or 16-bit, grey (replicated to 3 channels),
// colour or colour+alpha (alpha dropped); values divided by 255 or 65535. EXIF orientation is
// applied as OpenCV does.
at::Tensor read_image_rgb(const std::filesystem::path& path);

// `image`: [3,H,W] (RGB) or [H,W] / [1,H,W] (grey); float in [0,1] (clamped, NaN -> 0, rounded to
// 8 bits) or uint8. The format follows the extension (.png, .jpg, ...). Written atomically.
void write_image(const std::filesystem::path& path, const at::Tensor& image);

// 16-bit single-channel PNG -> [H,W] float metres (value / scale; 0 stays 0). An 8-bit, colour or
// non-PNG file is an error.
at::Tensor read_depth_png(const std::filesystem::path& path, float scale = 256.f);

// `depth` [H,W] metres (any float dtype) -> 16-bit PNG of round(depth * scale), clamped to
// [0, 65535/scale] m; non-finite or negative depth is written as 0 (invalid). Written atomically.
void write_depth_png(const std::filesystem::path& path, const at::Tensor& depth, float scale = 256.f);

// As read_image_rgb, from encoded bytes held in memory (e.g. the JPEG inside a Waymo record); errors
// name `what` in place of a file.
at::Tensor decode_image_rgb(const std::string& bytes, const std::string& what);

// Decodes and resizes in one step: [3,height,width] float RGB in [0,1], the antialiased bicubic resize
// of DESIGN §5.4 (io::resample_bicubic_aa on the 8/16-bit pixels, equal to at::_upsample_bicubic2d_aa
// of read_image_rgb's output up to float rounding). With `reduced_decode`, a JPEG decodes at the
// largest DCT scale 1/2, 1/4 or 1/8 that keeps it at least width × height: about 3× less decoding
// for a 1600-wide camera, and within 1 8-bit level on average of the full decode (max < 16; measured
// on every fixture by the readers' pixel-bound tests). The file must be native_width ×
// native_height; anything else is a trig::Error naming the file and both sizes.
at::Tensor read_image_rgb_resized(const std::filesystem::path& path, int64_t native_width, int64_t native_height,
                                  int64_t width, int64_t height, bool reduced_decode = true);
// As read_image_rgb_resized, from encoded bytes; errors name `what`.
at::Tensor decode_image_rgb_resized(const std::string& bytes, const std::string& what, int64_t native_width,
                                    int64_t native_height, int64_t width, int64_t height, bool reduced_decode = true);

// The largest image decoded or declared: 2^25 pixels (33.5 M: 8K UHD fits), checked on headers before
// anything is allocated (docs/reliability.md); OpenCV's own limit is 2^30.
constexpr int64_t kMaxImagePixels = int64_t{1} << 25;

// A camera size read from a file (calibration, scene.json): positive, at most kMaxImagePixels in all;
// otherwise a trig::Error naming the file and field.
void check_image_size(int64_t width, int64_t height, const std::string& file, const std::string& field);

// A PNG (IHDR) or JPEG (SOF) header declaring more than 2^25 pixels is a trig::Error naming `what`;
// other formats and headers that are not found pass (the decoder reports them). Every decode in the
// project checks this before allocating (docs/reliability.md). The whole buffer is walked segment by
// segment (a JPEG's frame header may follow APP segments of any size, e.g. an EXIF thumbnail).
void check_image_header(std::string_view bytes, const std::string& what);

// The DCT scale denominator (1, 2, 4 or 8) read_image_rgb_resized decodes a JPEG of the native size
// at for a width × height output.
int jpeg_scale_denominator(int64_t native_width, int64_t native_height, int64_t width, int64_t height);

}  // namespace trig::io
