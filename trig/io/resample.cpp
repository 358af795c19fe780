#include "trig/io/resample.h"

#include "trig/core/simd.h"

#include <ATen/ATen.h>

#include "trig/core/profiling.h"
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

namespace trig::io {
namespace {

// PIL's bicubic (Keys, a = −0.5), as at::_upsample_bicubic2d_aa.
double cubic(double x) {
  constexpr double a = -0.5;
  x = std::abs(x);
  if (x < 1.0) return ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0;
  if (x < 2.0) return ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a;
  return 0.0;
}

// The taps of one axis: output i reads source [first[i], first[i] + count[i]) with weights
// w[i·stride ...], normalised to sum `gain`. Index bounds as PyTorch's
// _compute_indices_min_size_weights_aa, with the scale taken from `extent` instead of in_size.
struct AxisTaps {
  std::vector<int64_t> first, count;
  std::vector<float> w;
  int64_t stride = 0;
};

AxisTaps axis_taps(int64_t in_size, double extent, int64_t out_size, double gain) {
  const double scale = extent / static_cast<double>(out_size);
  const double support = scale >= 1.0 ? 2.0 * scale : 2.0;
  const double inv = scale >= 1.0 ? 1.0 / scale : 1.0;
  AxisTaps t;
  t.stride = static_cast<int64_t>(std::ceil(support)) * 2 + 1;
  t.first.resize(out_size);
  t.count.resize(out_size);
  t.w.assign(static_cast<size_t>(out_size * t.stride), 0.f);
  std::vector<double> w(static_cast<size_t>(t.stride));
  for (int64_t i = 0; i < out_size; ++i) {
    const double center = scale * (static_cast<double>(i) + 0.5);
    const int64_t lo = std::max<int64_t>(static_cast<int64_t>(center - support + 0.5), 0);
    const int64_t hi = std::min<int64_t>(static_cast<int64_t>(center + support + 0.5), in_size);
    int64_t n = std::min<int64_t>(hi - lo, t.stride);
    double total = 0;
    for (int64_t j = 0; j < n; ++j) {
      w[j] = cubic((static_cast<double>(j + lo) - center + 0.5) * inv);
      total += w[j];
    }
    t.first[i] = lo;
    if (n <= 0 || total == 0.0) {
      // Degenerate extent (nothing in reach): the nearest source pixel.
      t.first[i] = std::clamp<int64_t>(static_cast<int64_t>(center), 0, in_size - 1);
      n = 1;
      w[0] = total = 1.0;
    }
    t.count[i] = n;
    for (int64_t j = 0; j < n; ++j) t.w[i * t.stride + j] = static_cast<float>(w[j] / total * gain);
  }
  return t;
}

// The two hot loops get an AVX2 clone (trig/core/simd.h).

// acc[0..n) = Σ_k w_k · row(first + k)[0..n): contiguous, so it vectorises.
template <class T>
inline void vertical_rows(const T* r, int64_t row_stride, const float* w, int64_t taps, int64_t n, float* acc) {
  for (int64_t i = 0; i < n; ++i) acc[i] = w[0] * static_cast<float>(r[i]);
  for (int64_t k = 1; k < taps; ++k) {
    r += row_stride;
    const float wk = w[k];
    for (int64_t i = 0; i < n; ++i) acc[i] += wk * static_cast<float>(r[i]);
  }
}
TRIG_SIMD_CLONES void vertical_u8(const uint8_t* r, int64_t row_stride, const float* w, int64_t taps, int64_t n, float* acc) {
  vertical_rows(r, row_stride, w, taps, n, acc);
}
TRIG_SIMD_CLONES void vertical_u16(const uint16_t* r, int64_t row_stride, const float* w, int64_t taps, int64_t n, float* acc) {
  vertical_rows(r, row_stride, w, taps, n, acc);
}

template <class T>
void vertical_pass(const T* src, int64_t row_stride, const AxisTaps& ty, int64_t y, int64_t n, float* acc) {
  const T* r = src + ty.first[y] * row_stride;
  if constexpr (sizeof(T) == 1) {
    vertical_u8(r, row_stride, &ty.w[y * ty.stride], ty.count[y], n, acc);
  } else {
    vertical_u16(r, row_stride, &ty.w[y * ty.stride], ty.count[y], n, acc);
  }
}

float unit(float v) { return std::min(std::max(v, 0.f), 1.f); }

// One output row from the vertically filtered row `acc` into the planes. Colour rows come padded
// to 4 floats a pixel, so that each tap is one 4-wide multiply-add.
typedef float float4 __attribute__((vector_size(16)));

TRIG_SIMD_CLONES void horizontal_rgbx(const float* acc4, const AxisTaps& tx, int64_t out_width, const int order[3],
                                      float* planes[3]) {
  for (int64_t x = 0; x < out_width; ++x) {
    const float* w = &tx.w[x * tx.stride];
    const float* a = acc4 + tx.first[x] * 4;
    float4 sum = {0.f, 0.f, 0.f, 0.f};
    for (int64_t k = 0; k < tx.count[x]; ++k) {
      float4 p;
      std::memcpy(&p, a + 4 * k, sizeof(p));
      sum += w[k] * p;
    }
    planes[0][x] = unit(sum[order[0]]);
    planes[1][x] = unit(sum[order[1]]);
    planes[2][x] = unit(sum[order[2]]);
  }
}

void horizontal_grey(const float* acc, const AxisTaps& tx, int64_t out_width, float* planes[3]) {
  for (int64_t x = 0; x < out_width; ++x) {
    const float* w = &tx.w[x * tx.stride];
    const float* a = acc + tx.first[x];
    float s0 = 0.f;
    for (int64_t k = 0; k < tx.count[x]; ++k) s0 += w[k] * a[k];
    planes[0][x] = planes[1][x] = planes[2][x] = unit(s0);
  }
}

template <class T>
void resample(const PixelSource& s, const AxisTaps& tx, const AxisTaps& ty, int64_t out_height, int64_t out_width,
              float* out) {
  const T* src = static_cast<const T*>(s.data);
  const int64_t stride = s.row_stride > 0 ? s.row_stride : s.width * s.channels;
  const int64_t n = s.width * s.channels;
  std::vector<float> acc(static_cast<size_t>(n));
  std::vector<float> acc4(s.channels == 3 ? static_cast<size_t>(s.width * 4) : 0);
  const int order_bgr[3] = {2, 1, 0}, order_rgb[3] = {0, 1, 2};
  const int* order = s.bgr ? order_bgr : order_rgb;
  const int64_t plane = out_height * out_width;
  for (int64_t y = 0; y < out_height; ++y) {
    vertical_pass(src, stride, ty, y, n, acc.data());
    float* planes[3] = {out + y * out_width, out + plane + y * out_width, out + 2 * plane + y * out_width};
    if (s.channels == 1) {
      horizontal_grey(acc.data(), tx, out_width, planes);
    } else if (s.channels == 4) {
      horizontal_rgbx(acc.data(), tx, out_width, order, planes);
    } else {
      for (int64_t x = 0; x < s.width; ++x) {
        acc4[4 * x] = acc[3 * x];
        acc4[4 * x + 1] = acc[3 * x + 1];
        acc4[4 * x + 2] = acc[3 * x + 2];
        acc4[4 * x + 3] = 0.f;
      }
      horizontal_rgbx(acc4.data(), tx, out_width, order, planes);
    }
  }
}

}  // namespace

at::Tensor resample_bicubic_aa(const PixelSource& s, int64_t out_height, int64_t out_width) {
  TORCH_CHECK(s.data != nullptr && s.width > 0 && s.height > 0, "resample_bicubic_aa: empty source");
  TORCH_CHECK(s.channels == 1 || s.channels == 3 || s.channels == 4, "resample_bicubic_aa: 1, 3 or 4 channels, got ",
              s.channels);
  TORCH_CHECK(out_height > 0 && out_width > 0, "resample_bicubic_aa: empty output ", out_height, "x", out_width);
  const double ex = s.extent_x > 0 ? s.extent_x : static_cast<double>(s.width);
  const double ey = s.extent_y > 0 ? s.extent_y : static_cast<double>(s.height);
  TORCH_CHECK(ex <= static_cast<double>(s.width) && ey <= static_cast<double>(s.height),
              "resample_bicubic_aa: extent ", ex, "x", ey, " exceeds the source ", s.width, "x", s.height);
  StageTimer timer(Stage::kResize);
  // 1/255 (1/65535) folds into the vertical weights.
  const AxisTaps tx = axis_taps(s.width, ex, out_width, 1.0);
  const AxisTaps ty = axis_taps(s.height, ey, out_height, s.sixteen ? 1.0 / 65535.0 : 1.0 / 255.0);
  auto out = at::empty({3, out_height, out_width}, at::kFloat);
  if (s.sixteen) {
    resample<uint16_t>(s, tx, ty, out_height, out_width, out.data_ptr<float>());
  } else {
    resample<uint8_t>(s, tx, ty, out_height, out_width, out.data_ptr<float>());
  }
  return out;
}

at::Tensor resample_bicubic_aa(const at::Tensor& hwc_bgr, int64_t out_height, int64_t out_width) {
  TORCH_CHECK(hwc_bgr.dim() == 3 && hwc_bgr.size(2) == 3 && hwc_bgr.scalar_type() == at::kByte && hwc_bgr.is_contiguous(),
              "resample_bicubic_aa: expected a contiguous uint8 [H,W,3] tensor, got ", hwc_bgr.sizes(), " ", hwc_bgr.scalar_type());
  PixelSource src;
  src.data = hwc_bgr.data_ptr();
  src.width = hwc_bgr.size(1);
  src.height = hwc_bgr.size(0);
  return resample_bicubic_aa(src, out_height, out_width);
}

}  // namespace trig::io
