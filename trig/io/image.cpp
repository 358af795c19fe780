#include "trig/io/image.h"
#include "trig/io/image_decode.h"

#include <ATen/ATen.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstring>
#include <utility>
#include <vector>

#include "trig/core/error.h"
#include "trig/core/profiling.h"
#include "trig/io/file.h"
#include "trig/io/resample.h"

namespace trig::io {
namespace {

std::string depth_name(int cv_depth) {
  switch (cv_depth) {
    case CV_8U: return "8-bit unsigned";
    case CV_8S: return "8-bit signed";
    case CV_16U: return "16-bit unsigned";
    case CV_16S: return "16-bit signed";
    case CV_32S: return "32-bit integer";
    case CV_32F: return "32-bit float";
    case CV_64F: return "64-bit float";
    default: return "unknown";
  }
}

uint32_t big_endian(std::string_view b, size_t at, int bytes) {
  uint32_t v = 0;
  for (int i = 0; i < bytes; ++i) v = v << 8 | static_cast<unsigned char>(b[at + i]);
  return v;
}

// Width and height from a PNG's IHDR or a JPEG's SOF marker; {0, 0} for other formats or when the
// header is not found (the decoder then reports it).
std::pair<int64_t, int64_t> header_size(std::string_view b) {
  if (b.size() >= 24 && std::memcmp(b.data(), "\x89PNG\r\n\x1a\n", 8) == 0 && std::memcmp(b.data() + 12, "IHDR", 4) == 0) {
    return {big_endian(b, 16, 4), big_endian(b, 20, 4)};
  }
  if (b.size() < 4 || static_cast<unsigned char>(b[0]) != 0xFF || static_cast<unsigned char>(b[1]) != 0xD8) return {0, 0};
  size_t at = 2;
  while (at + 4 <= b.size()) {
    if (static_cast<unsigned char>(b[at]) != 0xFF) return {0, 0};
    const unsigned marker = static_cast<unsigned char>(b[at + 1]);
    if (marker == 0xFF) {  // fill byte
      ++at;
      continue;
    }
    if (marker == 0xD8 || (marker >= 0xD0 && marker <= 0xD7) || marker == 0x01) {  // no length
      at += 2;
      continue;
    }
    if (marker == 0xDA || marker == 0xD9) return {0, 0};  // scan data before any frame header
    const size_t length = big_endian(b, at + 2, 2);
    const bool sof = marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
    if (sof && at + 9 <= b.size()) return {big_endian(b, at + 7, 2), big_endian(b, at + 5, 2)};
    if (length < 2) return {0, 0};
    at += 2 + length;
  }
  return {0, 0};
}

}  // namespace

void check_image_size(int64_t width, int64_t height, const std::string& file, const std::string& field) {
  TRIG_CHECK(width > 0 && height > 0, file, field, "image size must be positive, got ", width, "x", height);
  // Each side first: the product of two large sides can exceed int64.
  TRIG_CHECK(width <= kMaxImagePixels && height <= kMaxImagePixels && width * height <= kMaxImagePixels, file, field,
             "image size ", width, "x", height, " is more than the ", kMaxImagePixels, " pixels accepted (2^25)");
}

void check_image_header(std::string_view bytes, const std::string& name) {
  const auto [w, h] = header_size(bytes);
  // Each side first: w · h of two 32-bit sides can exceed int64.
  if (w > kMaxImagePixels || h > kMaxImagePixels || w * h > kMaxImagePixels) {
    TRIG_FAIL(name, "", "image header declares ", w, "x", h, " pixels, more than the ", kMaxImagePixels, " accepted (2^25)");
  }
}

cv::Mat decode_image(std::string_view bytes, const std::string& what, int flags, const DecodeChecks& checks) {
  if (bytes.empty()) TRIG_FAIL(what, "", "no bytes to decode (an empty file or record)");
  check_image_header(bytes, what);
  cv::Mat img;
  try {
    StageTimer timer(Stage::kDecode);
    const cv::Mat buf(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data()));
    img = cv::imdecode(buf, flags);
  } catch (const cv::Exception& e) {
    TRIG_FAIL(what, "", "cannot decode image: ", e.what());
  }
  if (img.empty()) TRIG_FAIL(what, "", "cannot decode image (corrupt file or unsupported format)");
  if (checks.plain_pixels) {
    if (img.depth() != CV_8U && img.depth() != CV_16U) {
      TRIG_FAIL(what, "", "unsupported pixel type: ", depth_name(img.depth()), " (8- or 16-bit expected)");
    }
    if (img.channels() != 1 && img.channels() != 3 && img.channels() != 4) {
      TRIG_FAIL(what, "", "unsupported channel count ", img.channels());
    }
  }
  if (checks.width > 0 && (img.cols != checks.width || img.rows != checks.height)) {
    TRIG_FAIL(what, "", "image is ", img.cols, "x", img.rows, ", expected ", checks.width, "x", checks.height,
              checks.size_source.empty() ? "" : " (" + checks.size_source + ")");
  }
  if (!img.isContinuous()) img = img.clone();
  return img;
}

at::Tensor hwc_bytes(const cv::Mat& img) {
  TORCH_CHECK(img.depth() == CV_8U && img.isContinuous(), "hwc_bytes: a continuous 8-bit image expected");
  auto* hold = new cv::Mat(img);
  return at::from_blob(hold->data, {img.rows, img.cols, img.channels()}, [hold](void*) { delete hold; }, at::kByte);
}

namespace {

void encode_and_write(const std::filesystem::path& path, const cv::Mat& img, const std::vector<int>& params = {}) {
  const std::string name = path.string();
  const std::string ext = path.extension().string();
  if (ext.empty()) TRIG_FAIL(name, "", "cannot choose an image format: the path has no extension");
  std::vector<uchar> out;
  bool ok = false;
  try {
    ok = cv::imencode(ext, img, out, params);
  } catch (const cv::Exception& e) {
    TRIG_FAIL(name, "", "cannot encode image as '", ext, "': ", e.what());
  }
  if (!ok) TRIG_FAIL(name, "", "cannot encode image as '", ext, "'");
  write_file_atomic(path, std::string_view(reinterpret_cast<const char*>(out.data()), out.size()));
}

// Encoded bytes -> [3,H,W] float RGB in [0,1]; `name` labels errors.
at::Tensor decode_rgb(const std::string& bytes, const std::string& name) {
  DecodeChecks plain;
  plain.plain_pixels = true;
  const cv::Mat img = decode_image(bytes, name, cv::IMREAD_ANYDEPTH | cv::IMREAD_ANYCOLOR, plain);
  const int depth = img.depth(), channels = img.channels();
  // Widened plane by plane straight from the decoded (BGR) pixels: no interleaved float copy.
  const int64_t h = img.rows, w = img.cols, plane = h * w;
  auto out = at::empty({3, h, w}, at::kFloat);
  float* dst = out.data_ptr<float>();
  const auto widen = [&](const auto* src, float divisor) {  // divided, not scaled: as ATen's div
    const int map[3] = {channels == 1 ? 0 : 2, channels == 1 ? 0 : 1, 0};  // RGB <- BGR(A) / grey
    for (int c = 0; c < 3; ++c) {
      float* d = dst + c * plane;
      const auto* s = src + map[c];
      for (int64_t i = 0; i < plane; ++i) d[i] = static_cast<float>(s[i * channels]) / divisor;
    }
  };
  if (depth == CV_16U) {
    widen(img.ptr<uint16_t>(), 65535.f);
  } else {
    widen(img.ptr<uint8_t>(), 255.f);
  }
  return out;
}

bool is_jpeg(const std::string& bytes) {
  return bytes.size() >= 3 && static_cast<unsigned char>(bytes[0]) == 0xFF && static_cast<unsigned char>(bytes[1]) == 0xD8 &&
         static_cast<unsigned char>(bytes[2]) == 0xFF;
}

std::string size_text(int64_t w, int64_t h) { return std::to_string(w) + "x" + std::to_string(h); }

at::Tensor decode_resized(const std::string& bytes, const std::string& name, int64_t native_w, int64_t native_h,
                          int64_t width, int64_t height, bool reduced_decode) {
  TRIG_CHECK(width > 0 && height > 0, name, "", "cannot resize to an empty ", size_text(width, height), " image");
  const int d = reduced_decode && is_jpeg(bytes) ? jpeg_scale_denominator(native_w, native_h, width, height) : 1;
  int flags = cv::IMREAD_ANYDEPTH | cv::IMREAD_ANYCOLOR;
  if (d == 2) flags = cv::IMREAD_REDUCED_COLOR_2;
  if (d == 4) flags = cv::IMREAD_REDUCED_COLOR_4;
  if (d == 8) flags = cv::IMREAD_REDUCED_COLOR_8;
  DecodeChecks plain;
  plain.plain_pixels = true;
  cv::Mat img = decode_image(bytes, name, flags, plain);
  // libjpeg's scaled output is ceil(native / d) pixels.
  const int64_t expect_w = (native_w + d - 1) / d, expect_h = (native_h + d - 1) / d;
  if (img.cols != expect_w || img.rows != expect_h) {
    if (d > 1) img = decode_image(bytes, name, cv::IMREAD_ANYDEPTH | cv::IMREAD_ANYCOLOR, plain);
    TRIG_CHECK(d > 1 && img.cols == native_w && img.rows == native_h, name, "", "image is ", size_text(img.cols, img.rows),
               ", expected ", size_text(native_w, native_h));
  }
  const int depth = img.depth();
  PixelSource src;
  src.data = img.data;
  src.width = img.cols;
  src.height = img.rows;
  src.row_stride = static_cast<int64_t>(img.step1());
  src.channels = img.channels();
  src.bgr = true;
  src.sixteen = depth == CV_16U;
  const int64_t scale = img.cols == native_w ? 1 : d;
  src.extent_x = static_cast<double>(native_w) / static_cast<double>(scale);
  src.extent_y = static_cast<double>(native_h) / static_cast<double>(scale);
  return resample_bicubic_aa(src, height, width);
}

}  // namespace

at::Tensor read_image_rgb(const std::filesystem::path& path) {
  std::string bytes;
  {
    StageTimer timer(Stage::kRead);
    bytes = read_file(path);
  }
  return decode_rgb(bytes, path.string());
}

void write_image(const std::filesystem::path& path, const at::Tensor& image) {
  const std::string name = path.string();
  if (!image.defined()) TRIG_FAIL(name, "", "cannot write an undefined tensor");
  at::Tensor t = image.detach().to(at::kCPU);
  if (t.dim() == 3 && t.size(0) == 1) t = t[0];
  const bool colour = t.dim() == 3 && t.size(0) == 3;
  if (!colour && t.dim() != 2) {
    TRIG_FAIL(name, "", "image tensor must be [3,H,W], [1,H,W] or [H,W], got ", t.sizes());
  }
  if (t.scalar_type() != at::kByte) {
    if (!at::isFloatingType(t.scalar_type())) TRIG_FAIL(name, "", "image tensor must be float in [0,1] or uint8, got ", t.scalar_type());
    t = at::nan_to_num(t.to(at::kFloat), 0.0, 1.0, 0.0).clamp(0.0, 1.0).mul(255.0).round().to(at::kByte);
  }
  if (colour) t = t.permute({1, 2, 0});
  t = t.contiguous();
  const int h = static_cast<int>(t.size(0)), w = static_cast<int>(t.size(1));
  if (h == 0 || w == 0) TRIG_FAIL(name, "", "cannot write an empty image ", image.sizes());
  cv::Mat img(h, w, colour ? CV_8UC3 : CV_8UC1, t.data_ptr());
  cv::Mat out;
  if (colour) {
    cv::cvtColor(img, out, cv::COLOR_RGB2BGR);
  } else {
    out = img;
  }
  encode_and_write(path, out);
}

at::Tensor read_depth_png(const std::filesystem::path& path, float scale) {
  const std::string name = path.string();
  if (!(scale > 0.f) || !std::isfinite(scale)) TRIG_FAIL(name, "", "depth scale must be positive, got ", scale);
  std::string bytes;
  {
    StageTimer timer(Stage::kRead);
    bytes = read_file(path);
  }
  // Only PNG is accepted: a 16-bit TIFF would decode too, but is not the prepared format.
  if (bytes.size() < 8 || std::memcmp(bytes.data(), "\x89PNG\r\n\x1a\n", 8) != 0) {
    TRIG_FAIL(name, "", "not a PNG file (a depth map must be a 16-bit single-channel PNG)");
  }
  const cv::Mat img = decode_image(bytes, name, cv::IMREAD_UNCHANGED);
  if (img.depth() != CV_16U || img.channels() != 1) {
    TRIG_FAIL(name, "", "depth PNG must be 16-bit single-channel, got ", depth_name(img.depth()), " with ", img.channels(),
              " channel(s)");
  }
  // Converted straight into the tensor's memory; 0 stays exactly 0.
  auto out = at::empty({img.rows, img.cols}, at::kFloat);
  cv::Mat wide(img.rows, img.cols, CV_32F, out.data_ptr<float>());
  img.convertTo(wide, CV_32F, 1.0 / scale);
  return out;
}

void write_depth_png(const std::filesystem::path& path, const at::Tensor& depth, float scale) {
  const std::string name = path.string();
  if (!(scale > 0.f) || !std::isfinite(scale)) TRIG_FAIL(name, "", "depth scale must be positive, got ", scale);
  if (path.extension() != ".png") TRIG_FAIL(name, "", "depth maps are written as .png, got extension '", path.extension().string(), "'");
  if (!depth.defined() || depth.dim() != 2 || !at::isFloatingType(depth.scalar_type())) {
    TRIG_FAIL(name, "", "depth must be a float [H,W] tensor, got ", depth.defined() ? depth.sizes().vec() : std::vector<int64_t>{},
              depth.defined() ? std::string(" ") + c10::toString(depth.scalar_type()) : std::string(" undefined"));
  }
  if (depth.size(0) == 0 || depth.size(1) == 0) TRIG_FAIL(name, "", "cannot write an empty depth map ", depth.sizes());
  at::Tensor d = depth.detach().to(at::kCPU, at::kDouble);
  // Non-finite and negative depth is invalid (0); the rest is clamped to the 16-bit range.
  d = at::where(at::isfinite(d), d, at::zeros_like(d)).clamp_min(0.0);
  at::Tensor q = d.mul(static_cast<double>(scale)).round().clamp(0.0, 65535.0).to(at::kInt).contiguous();
  cv::Mat wide(static_cast<int>(q.size(0)), static_cast<int>(q.size(1)), CV_32S, q.data_ptr());
  cv::Mat img;
  wide.convertTo(img, CV_16U);
  encode_and_write(path, img);
}

at::Tensor decode_image_rgb(const std::string& bytes, const std::string& what) { return decode_rgb(bytes, what); }

int jpeg_scale_denominator(int64_t native_width, int64_t native_height, int64_t width, int64_t height) {
  int d = 1;
  while (d < 8 && native_width / (2 * d) >= width && native_height / (2 * d) >= height) d *= 2;
  return d;
}

at::Tensor read_image_rgb_resized(const std::filesystem::path& path, int64_t native_width, int64_t native_height,
                                  int64_t width, int64_t height, bool reduced_decode) {
  std::string bytes;
  {
    StageTimer timer(Stage::kRead);
    bytes = read_file(path);
  }
  return decode_resized(bytes, path.string(), native_width, native_height, width, height, reduced_decode);
}

at::Tensor decode_image_rgb_resized(const std::string& bytes, const std::string& what, int64_t native_width,
                                    int64_t native_height, int64_t width, int64_t height, bool reduced_decode) {
  return decode_resized(bytes, what, native_width, native_height, width, height, reduced_decode);
}

}  // namespace trig::io
