#include "trig/core/runtime.h"

#include <ATen/Parallel.h>
#include <ATen/Context.h>
#include <ATen/detail/CUDAHooksInterface.h>
#include <torch/version.h>

#include "trig/core/compat.h"
#if TRIG_TORCH_VERSION_AT_LEAST(2, 9)
#include <c10/core/CachingDeviceAllocator.h>
#endif

#include <climits>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <thread>

#if defined(__GLIBC__)
#include <malloc.h>
#include <unistd.h>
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

double resident_peak_mb() {
  std::FILE* f = std::fopen("/proc/self/status", "r");
  if (f == nullptr) return 0;
  char line[256];
  double kb = 0;
  while (std::fgets(line, sizeof(line), f) != nullptr)
    if (std::sscanf(line, "VmHWM: %lf kB", &kb) == 1) break;
  std::fclose(f);
  return kb / 1024.0;
}

int64_t physical_memory_bytes() {
  const long pages = ::sysconf(_SC_PHYS_PAGES), size = ::sysconf(_SC_PAGESIZE);
  return pages > 0 && size > 0 ? static_cast<int64_t>(pages) * size : 0;
}

double device_peak_allocated_mb(c10::Device device) {
#if TRIG_TORCH_VERSION_AT_LEAST(2, 9)
  if (device.is_cpu()) return -1;
  const auto stats = c10::getDeviceAllocator(device.type())->getDeviceStats(device.has_index() ? device.index() : 0);
  return static_cast<double>(stats.allocated_bytes[0].peak) / (1024.0 * 1024.0);  // [0]: the aggregate pool
#else
  (void)device;
  return -1;
#endif
}

void reset_device_peak_allocated(c10::Device device) {
#if TRIG_TORCH_VERSION_AT_LEAST(2, 9)
  if (!device.is_cpu()) c10::getDeviceAllocator(device.type())->resetPeakStats(device.has_index() ? device.index() : 0);
#else
  (void)device;
#endif
}

}  // namespace trig
