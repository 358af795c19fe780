#include "trig/io/image.h"

#include <ATen/ATen.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstring>
#include <vector>

#include "trig/core/error.h"
#include "trig/io/file.h"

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

// Decodes a file's bytes (read_file gives the missing / unreadable / directory errors).
cv::Mat decode(const std::string& name, const std::string& bytes, int flags) {
  if (bytes.empty()) TRIG_FAIL(name, "", "empty file, cannot decode an image");
  cv::Mat img;
  try {
    const cv::Mat buf(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data()));
    img = cv::imdecode(buf, flags);
  } catch (const cv::Exception& e) {
    TRIG_FAIL(name, "", "cannot decode image: ", e.what());
  }
  if (img.empty()) TRIG_FAIL(name, "", "cannot decode image (corrupt file or unsupported format)");
  return img;
}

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
  cv::Mat img = decode(name, bytes, cv::IMREAD_ANYDEPTH | cv::IMREAD_ANYCOLOR);
  const int depth = img.depth();
  if (depth != CV_8U && depth != CV_16U) TRIG_FAIL(name, "", "unsupported pixel type: ", depth_name(depth), " (8- or 16-bit expected)");
  cv::Mat rgb;
  switch (img.channels()) {
    case 1: cv::cvtColor(img, rgb, cv::COLOR_GRAY2RGB); break;
    case 3: cv::cvtColor(img, rgb, cv::COLOR_BGR2RGB); break;
    case 4: cv::cvtColor(img, rgb, cv::COLOR_BGRA2RGB); break;
    default: TRIG_FAIL(name, "", "unsupported channel count ", img.channels());
  }
  if (!rgb.isContinuous()) rgb = rgb.clone();
  const int64_t h = rgb.rows, w = rgb.cols;
  const bool sixteen = depth == CV_16U;
  // at::kUInt16 does not exist in LibTorch 1.13: widen 16-bit pixels through int32.
  at::Tensor hwc;
  if (sixteen) {
    cv::Mat wide;
    rgb.convertTo(wide, CV_32S);
    hwc = at::from_blob(wide.data, {h, w, 3}, at::kInt).clone();
  } else {
    hwc = at::from_blob(rgb.data, {h, w, 3}, at::kByte).clone();
  }
  return hwc.permute({2, 0, 1}).to(at::kFloat).div_(sixteen ? 65535.f : 255.f).contiguous();
}

}  // namespace

at::Tensor read_image_rgb(const std::filesystem::path& path) { return decode_rgb(read_file(path), path.string()); }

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
  const std::string bytes = read_file(path);
  // Only PNG is accepted: a 16-bit TIFF would decode too, but is not the prepared format.
  if (bytes.size() < 8 || std::memcmp(bytes.data(), "\x89PNG\r\n\x1a\n", 8) != 0) {
    TRIG_FAIL(name, "", "not a PNG file (a depth map must be a 16-bit single-channel PNG)");
  }
  const cv::Mat img = decode(name, bytes, cv::IMREAD_UNCHANGED);
  if (img.depth() != CV_16U || img.channels() != 1) {
    TRIG_FAIL(name, "", "depth PNG must be 16-bit single-channel, got ", depth_name(img.depth()), " with ", img.channels(),
              " channel(s)");
  }
  cv::Mat wide;
  img.convertTo(wide, CV_32F, 1.0 / scale);  // 0 stays exactly 0
  return at::from_blob(wide.data, {wide.rows, wide.cols}, at::kFloat).clone();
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

}  // namespace trig::io
