#pragma once
// The one decode path for encoded image bytes, a file's or a record's (a Waymo JPEG), for the readers
// that need OpenCV's pixels rather than io::read_image_rgb's tensor (undistortion remaps the decoded
// bytes). In order: the bytes are non-empty, the header declares at most kMaxImagePixels (before
// anything is allocated), cv::imdecode runs under the decode stage timer, and what it returns is
// checked as asked. Every failure is a trig::Error naming `what` (a path, or "file: record 3: FRONT").
#include <ATen/core/Tensor.h>
#include <opencv2/core/mat.hpp>

#include <cstdint>
#include <string>
#include <string_view>

namespace trig::io {

struct DecodeChecks {
  int64_t width = 0, height = 0;  // > 0: the decoded image must be width × height
  std::string size_source;        // who declares that size, for the message ("the calibration", ...)
  bool plain_pixels = false;      // 8- or 16-bit, with 1, 3 or 4 channels
};

// `flags`: cv::IMREAD_*. The result is continuous.
cv::Mat decode_image(std::string_view bytes, const std::string& what, int flags, const DecodeChecks& checks = {});

// An 8-bit interleaved image as a [H,W,C] uint8 tensor that keeps the Mat's pixels alive (no copy).
at::Tensor hwc_bytes(const cv::Mat& img);

}  // namespace trig::io
