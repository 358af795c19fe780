#include "trig/core/runtime.h"

#include <ATen/Parallel.h>
#include <ATen/Context.h>
#include <ATen/detail/CUDAHooksInterface.h>
#include <torch/version.h>

#include <climits>
#include <cstdlib>
#include <cstring>
#include <thread>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include "trig/core/error.h"

namespace trig {

int hardware_threads() {
  const unsigned n = std::thread::hardware_concurrency();
  return n == 0 ? 1 : static_cast<int>(n);
}

c10::Device parse_device(const std::string& name) {
  c10::Device device(c10::kCPU);
  try {
    device = c10::Device(name);
  } catch (const c10::Error&) {
    TRIG_FAIL("", "device", "cannot parse '", name, "' (use cpu, cuda or cuda:N)");
  }
  TRIG_CHECK(device.is_cpu() || device.is_cuda(), "", "device", "'", name, "' is not supported (use cpu or cuda)");
  if (device.is_cuda()) {
    TRIG_CHECK(at::hasCUDA(), "", "device", "'", name, "' requested but this LibTorch (", TORCH_VERSION,
               ") has no CUDA or no GPU is visible; build against a CUDA LibTorch (Torch_DIR) or use --device cpu");
    const int count = at::detail::getCUDAHooks().getNumGPUs();
    TRIG_CHECK(!device.has_index() || device.index() < count, "", "device", "'", name, "' requested but only ",
               count, " GPU(s) are visible");
  }
  return device;
}

namespace {
bool freed_memory_kept = false;

bool user_tuned_malloc() {
  const char* tunables = std::getenv("GLIBC_TUNABLES");
  if (tunables != nullptr && std::strstr(tunables, "glibc.malloc.") != nullptr) return true;
  for (const char* name : {"MALLOC_MMAP_MAX_", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_"}) {
    if (std::getenv(name) != nullptr) return true;
  }
  return false;
}
}  // namespace

bool keep_freed_memory() {
#if defined(__GLIBC__)
  if (freed_memory_kept) return true;
  if (user_tuned_malloc()) return false;
  freed_memory_kept = mallopt(M_MMAP_MAX, 0) == 1 && mallopt(M_TRIM_THRESHOLD, INT_MAX) == 1;
  return freed_memory_kept;
#else
  return false;
#endif
}

c10::Device init_runtime(const RuntimeOptions& options) {
  TRIG_CHECK(options.threads >= 0, "", "threads", "must be >= 0 (0 = all cores), got ", options.threads);
  const int threads = options.threads == 0 ? hardware_threads() : options.threads;
  at::set_num_threads(threads);
  if (options.keep_freed_memory) keep_freed_memory();
  return parse_device(options.device);
}

bool torch_built_with_cuda() { return at::detail::getCUDAHooks().hasCUDART(); }

std::string torch_cuda_runtime_version() {
  if (!torch_built_with_cuda()) return "";
  const long v = at::detail::getCUDAHooks().versionCUDART();  // CUDART_VERSION: 1000·major + 10·minor
  return std::to_string(v / 1000) + "." + std::to_string((v % 1000) / 10);
}

std::string runtime_summary() {
  const std::string build = torch_built_with_cuda() ? "CUDA " + torch_cuda_runtime_version() + " build" : "CPU build";
  std::string s = std::string("LibTorch ") + TORCH_VERSION + " (" + build + "), " +
                  std::to_string(at::get_num_threads()) + " intra-op thread(s), " +
                  std::to_string(at::hasCUDA() ? at::detail::getCUDAHooks().getNumGPUs() : 0) + " visible GPU(s), " +
                  (freed_memory_kept ? "freed memory kept in the heap" : "freed memory left to the allocator's own policy");
  return s;
}

}  // namespace trig
