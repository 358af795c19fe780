#pragma once
// Process-wide runtime set-up: intra-op threads, the heap's policy for freed memory and the compute
// device. LibTorch defaults to a single intra-op thread on these machines (DESIGN §3), so every tool
// sets threads explicitly.

#include <c10/core/Device.h>

#include <string>

namespace trig {

struct RuntimeOptions {
  int threads = 0;             // intra-op threads; 0 = all hardware threads
  std::string device = "cpu";  // cpu | cuda | cuda:N
  // Keep the memory LibTorch frees in the process's heap for the next tensor instead of handing it
  // back to the OS (keep_freed_memory). Off by default: it trades peak memory for system time.
  bool keep_freed_memory = false;
};

// Number of hardware threads (>= 1).
int hardware_threads();

// Parses "cpu", "cuda", "cuda:N". Throws trig::Error when the device is malformed, or is CUDA and this
// LibTorch build has no CUDA or no such GPU.
c10::Device parse_device(const std::string& name);

// glibc's malloc serves blocks above its mmap threshold (128 KiB, rising to at most 32 MiB) from
// fresh mappings and unmaps them on free, and trims the heap's free top: every large CPU tensor then
// costs page faults and the kernel's zeroing of its pages, on every step. This turns both off
// (mallopt M_MMAP_MAX = 0, M_TRIM_THRESHOLD = INT_MAX), so that freed memory is reused in place.
// Measured (docs/benchmarks.md, "Heap policy"): the medium forward's process takes 7x fewer page
// faults and a fifth of the system time, at +22 % peak RSS, but its wall time moved within the
// machine's drift; the `tiny` training step was 5-20 % faster at +1 % peak RSS. Process-wide and
// irreversible. Returns whether it is in effect: false where it does not apply (not glibc, or the
// user set glibc's own malloc tunables in GLIBC_TUNABLES or MALLOC_*_ variables, which are left to
// rule).
bool keep_freed_memory();

// Applies the thread count (0 = hardware_threads()) and the heap policy, and validates the device;
// returns the device.
c10::Device init_runtime(const RuntimeOptions& options);

// One line: LibTorch version, threads, visible GPUs, whether keep_freed_memory is in effect.
std::string runtime_summary();

// Whether this LibTorch was built with CUDA (true for a CUDA build even where no GPU is visible), and
// its CUDA runtime version as "13.0" ("" for a CPU build).
bool torch_built_with_cuda();
std::string torch_cuda_runtime_version();

// The resident-memory high-water mark of this process (VmHWM), MB; 0 where unreadable.
double resident_peak_mb();
// This machine's physical memory in bytes (0 where unknown).
int64_t physical_memory_bytes();
// The peak of the caching allocator's allocated bytes on an accelerator (torch.cuda.max_memory_allocated),
// MB, and its reset; -1 / no-op on the CPU and on LibTorch < 2.9 (no device-generic allocator stats).
double device_peak_allocated_mb(c10::Device device);
void reset_device_peak_allocated(c10::Device device);

}  // namespace trig
