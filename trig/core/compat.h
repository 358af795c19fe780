#pragma once
// The one place that hides differences between LibTorch versions (1.13 is Debian's; any >= 1.13
// may be given through Torch_DIR). Code elsewhere uses these names, never raw version checks.

#include <ATen/ATen.h>
#include <ATen/autocast_mode.h>
#include <torch/version.h>

#define TRIG_TORCH_VERSION_AT_LEAST(major, minor) \
  (TORCH_VERSION_MAJOR > (major) || (TORCH_VERSION_MAJOR == (major) && TORCH_VERSION_MINOR >= (minor)))

namespace trig::compat {

// at::scaled_dot_product_attention (fused / memory-efficient kernels) exists from LibTorch 2.0.
constexpr bool kHasScaledDotProductAttention = TRIG_TORCH_VERSION_AT_LEAST(2, 0);

// Softmax attention over the last two dims: q (...,Lq,D), k/v (...,Lk,D); q is NOT pre-scaled.
// Only callable when kHasScaledDotProductAttention; the model's chunked kernel covers 1.13.
inline at::Tensor scaled_dot_product_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v) {
#if TRIG_TORCH_VERSION_AT_LEAST(2, 0)
  return at::scaled_dot_product_attention(q, k, v);
#else
  TORCH_CHECK(false, "scaled_dot_product_attention needs LibTorch >= 2.0 (this is ", TORCH_VERSION, ")");
#endif
}

// Autocast on CUDA: the free functions were renamed with a device argument in 2.4.
inline void set_cuda_autocast(bool enabled, at::ScalarType dtype) {
#if TRIG_TORCH_VERSION_AT_LEAST(2, 4)
  at::autocast::set_autocast_enabled(at::kCUDA, enabled);
  at::autocast::set_autocast_dtype(at::kCUDA, dtype);
#else
  at::autocast::set_enabled(enabled);
  at::autocast::set_autocast_gpu_dtype(dtype);
#endif
}

inline bool cuda_autocast_enabled() {
#if TRIG_TORCH_VERSION_AT_LEAST(2, 4)
  return at::autocast::is_autocast_enabled(at::kCUDA);
#else
  return at::autocast::is_enabled();
#endif
}

// bf16 (or another dtype) autocast on CUDA for a scope; does nothing when `enabled` is false.
class CudaAutocastGuard {
 public:
  CudaAutocastGuard(bool enabled, at::ScalarType dtype = at::kBFloat16) : enabled_(enabled) {
    if (enabled_) set_cuda_autocast(true, dtype);
  }
  ~CudaAutocastGuard() {
    if (enabled_) set_cuda_autocast(false, at::kBFloat16);
  }
  CudaAutocastGuard(const CudaAutocastGuard&) = delete;
  CudaAutocastGuard& operator=(const CudaAutocastGuard&) = delete;

 private:
  bool enabled_;
};

}  // namespace trig::compat
