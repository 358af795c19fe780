#pragma once
// The one place that hides differences between LibTorch versions (1.13 is Debian's; any >= 1.13
// may be given through Torch_DIR). Code elsewhere uses these names, never raw version checks.

#include <ATen/ATen.h>
#include <ATen/autocast_mode.h>
#include <torch/version.h>

#define TRIG_TORCH_VERSION_AT_LEAST(major, minor) \
  (TORCH_VERSION_MAJOR > (major) || (TORCH_VERSION_MAJOR == (major) && TORCH_VERSION_MINOR >= (minor)))

// get_if / holds_alternative on LibTorch's option variants (conv padding, padding mode): c10::variant
// in 1.x, whose functions ADL finds, std::variant from 2.x. Decided by the type, not the version.
#include <variant>
namespace trig::compat {
template <class T, class Variant>
auto variant_get_if(const Variant* v) {
  using std::get_if;
  return get_if<T>(v);
}
template <class T, class Variant>
bool variant_holds(const Variant& v) {
  using std::holds_alternative;
  return holds_alternative<T>(v);
}
}  // namespace trig::compat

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

inline at::ScalarType cuda_autocast_dtype() {
#if TRIG_TORCH_VERSION_AT_LEAST(2, 4)
  return at::autocast::get_autocast_dtype(at::kCUDA);
#else
  return at::autocast::get_autocast_gpu_dtype();
#endif
}

// bf16 (or another dtype) autocast on CUDA for a scope; does nothing when `enabled` is false. On exit
// the state before it (enabled or not, and its dtype) is back, so guards nest.
class CudaAutocastGuard {
 public:
  CudaAutocastGuard(bool enabled, at::ScalarType dtype = at::kBFloat16)
      : enabled_(enabled), was_enabled_(cuda_autocast_enabled()), was_dtype_(cuda_autocast_dtype()) {
    if (enabled_) set_cuda_autocast(true, dtype);
  }
  ~CudaAutocastGuard() {
    if (enabled_) set_cuda_autocast(was_enabled_, was_dtype_);
  }
  CudaAutocastGuard(const CudaAutocastGuard&) = delete;
  CudaAutocastGuard& operator=(const CudaAutocastGuard&) = delete;

 private:
  bool enabled_;
  bool was_enabled_;
  at::ScalarType was_dtype_;
};

}  // namespace trig::compat
