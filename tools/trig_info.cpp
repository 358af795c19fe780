// trig_info: what this build runs on (LibTorch, threads, device, BLAS speed), a resolved config, or
// the tensors inside a weights file.
//
//   trig_info                                   environment + measured sgemm rate
//   trig_info --config configs/x.yaml --set a.b=1   the resolved config as YAML
//   trig_info --inspect model.safetensors       name, dtype and shape of every tensor

#include <ATen/ATen.h>
#include <opencv2/core/version.hpp>

#include <chrono>
#include <iostream>

#include "tools/common/cli.h"
#include "trig/core/config.h"
#include "trig/core/runtime.h"
#include "trig/io/safetensors.h"
#include "trig/io/torch_checkpoint.h"
#include "trig/model/layers.h"
#include "trig/train/distributed.h"

namespace {

// Measured single-precision GEMM rate: Debian's libtorch falls back to the reference BLAS
// (~4 GFLOP/s here) unless OpenBLAS is installed (~80 GFLOP/s), DESIGN §3.
double measure_sgemm_gflops(int64_t n, int reps) {
  const auto a = at::rand({n, n});
  const auto b = at::rand({n, n});
  auto c = at::matmul(a, b);  // warm-up
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < reps; ++i) c = at::matmul(a, b);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return 2.0 * n * n * n * reps / seconds / 1e9;
}

std::string shape_of(const at::Tensor& t) {
  std::string s;
  for (int64_t d : t.sizes()) s += (s.empty() ? "" : "x") + std::to_string(d);
  return s.empty() ? "scalar" : s;
}

// name <TAB> dtype <TAB> shape for every tensor, then a total.
int inspect_weights(const std::string& path) {
  const bool safetensors = path.size() >= 12 && path.substr(path.size() - 12) == ".safetensors";
  const auto tensors = safetensors ? trig::io::SafetensorsFile::open(path).load_all() : trig::io::load_state_dict(path);
  int64_t numel = 0;
  for (const auto& [name, t] : tensors) {
    std::cout << name << "\t" << c10::toString(t.scalar_type()) << "\t" << shape_of(t) << "\n";
    numel += t.numel();
  }
  std::cout << tensors.size() << " tensors, " << numel << " values\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Show the environment TRIG runs in, a resolved config, or the tensors of a weights file", "trig_info"};
  trig::tools::CommonArgs common;
  trig::tools::add_common_options(app, common);
  std::string config_path, inspect_path;
  std::vector<std::string> overrides;
  bool skip_blas = false;
  app.add_option("--config", config_path, "Print this YAML config after _base_ inheritance and --set overrides");
  app.add_option("--set", overrides, "Override a config key: --set a.b.c=value (repeatable)");
  app.add_option("--inspect", inspect_path, "List the tensors of a .safetensors, .pt or .pth file");
  app.add_flag("--no-blas-check", skip_blas, "Skip the sgemm measurement");
  return trig::tools::run_tool(app, common, argc, argv, [&](c10::Device device) {
    if (!config_path.empty()) {
      std::cout << trig::Config::load(config_path, overrides).to_yaml();
      return 0;
    }
    if (!inspect_path.empty()) {
      return inspect_weights(inspect_path);
    }
    std::cout << "trig " << TRIG_VERSION << "\n"
              << trig::runtime_summary() << "\n"
              << "attention kernel "
              << trig::model::attention_kernel_name(trig::model::resolve_attention_kernel(trig::model::AttentionKernel::kAuto))
              << " (auto)\n"
              << "OpenCV " << CV_VERSION << "\n"
              << "device " << device.str() << "\n";
    // The NCCL this build was compiled against and the one LibTorch loaded: they must agree.
    const auto nccl = trig::train::nccl_versions();
    if (!nccl.header.empty() || !nccl.runtime.empty()) {
      std::cout << "NCCL header " << (nccl.header.empty() ? "none (no ProcessGroupNCCL)" : nccl.header) << ", runtime "
                << (nccl.runtime.empty() ? "not loaded" : nccl.runtime) << "\n";
      if (!nccl.header.empty() && !nccl.runtime.empty() && nccl.header != nccl.runtime) {
        std::cout << "warning: nccl.h and the loaded libnccl differ; reconfigure so that CMake finds the wheel's "
                     "nvidia/nccl/include\n";
      }
    }
    if (!skip_blas) {
      const double gflops = measure_sgemm_gflops(1024, 10);
      std::cout << "sgemm 1024x1024: " << gflops << " GFLOP/s\n";
      if (gflops < 20) {
        std::cout << "warning: matrix products are slow; install libopenblas0-pthread (scripts/install_deps.sh)\n";
      }
    }
    return 0;
  });
}
