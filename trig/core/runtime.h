#pragma once
// Process-wide runtime set-up: intra-op threads and the compute device. LibTorch defaults to a
// single intra-op thread on these machines (DESIGN §3), so every tool sets threads explicitly.

#include <c10/core/Device.h>

#include <string>

namespace trig {

struct RuntimeOptions {
  int threads = 0;             // intra-op threads; 0 = all hardware threads
  std::string device = "cpu";  // cpu | cuda | cuda:N
};

// Number of hardware threads (>= 1).
int hardware_threads();

// Parses "cpu", "cuda", "cuda:N". Throws trig::Error when the device is malformed, or is CUDA and this
// LibTorch build has no CUDA or no such GPU.
c10::Device parse_device(const std::string& name);

// Applies the thread count (0 = hardware_threads()) and validates the device; returns the device.
c10::Device init_runtime(const RuntimeOptions& options);

// One line: LibTorch version, threads, CUDA availability, BLAS.
std::string runtime_summary();

// Whether this LibTorch was built with CUDA (true for a CUDA build even where no GPU is visible), and
// its CUDA runtime version as "13.0" ("" for a CPU build).
bool torch_built_with_cuda();
std::string torch_cuda_runtime_version();

}  // namespace trig
