#include <ATen/Parallel.h>
#include <ATen/Context.h>
#include <gtest/gtest.h>
#include <torch/version.h>

#include <sys/resource.h>

#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>
#include <vector>

#include "trig/core/compat.h"
#include "trig/core/error.h"
#include "trig/core/runtime.h"

namespace trig {

TEST(Runtime, ThreadsDefaultToAllCores) {
  init_runtime({0, "cpu"});
  EXPECT_EQ(at::get_num_threads(), hardware_threads());
  init_runtime({1, "cpu"});
  EXPECT_EQ(at::get_num_threads(), 1);
  init_runtime({0, "cpu"});
  EXPECT_THROW(init_runtime({-2, "cpu"}), Error);
}

TEST(Runtime, DeviceParsing) {
  EXPECT_TRUE(parse_device("cpu").is_cpu());
  EXPECT_THROW(parse_device("tpu:3"), Error);
  EXPECT_THROW(parse_device("cuda:x"), Error);
  if (!at::hasCUDA()) {
    try {
      parse_device("cuda");
      FAIL() << "cuda accepted without CUDA";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("--device cpu"), std::string::npos);
    }
  }
  EXPECT_NE(runtime_summary().find("LibTorch"), std::string::npos);
}

// Minor page faults taken by three rounds of a step-like pattern: tensors of 3 to 96 MiB with small
// ones between them, all filled, then all freed. Two rounds before them warm the heap.
long faults_of_three_rounds() {
  auto round = [] {
    std::vector<at::Tensor> live;
    for (const int64_t mib : {40, 3, 96, 8, 64, 33}) {
      live.push_back(at::empty({mib << 18}, at::kFloat).fill_(1.0f));
      live.push_back(at::empty({100}, at::kFloat).fill_(0.0f));
    }
  };
  round();
  round();
  rusage before{}, after{};
  getrusage(RUSAGE_SELF, &before);
  for (int i = 0; i < 3; ++i) round();
  getrusage(RUSAGE_SELF, &after);
  return after.ru_minflt - before.ru_minflt;
}

// ctest runs each test in its own process, so the heap is glibc's default when this starts.
#if defined(__has_feature)
#if __has_feature(address_sanitizer)
#define TRIG_TEST_ASAN 1
#endif
#endif
#if defined(__SANITIZE_ADDRESS__)
#define TRIG_TEST_ASAN 1
#endif

TEST(Runtime, KeptFreedMemoryIsReusedWithoutPageFaults) {
#if !defined(__GLIBC__)
  GTEST_SKIP() << "the heap policy applies to glibc's malloc only";
#elif defined(TRIG_TEST_ASAN)
  GTEST_SKIP() << "ASan's allocator replaces glibc's malloc and ignores mallopt: the heap policy cannot apply";
#else
  constexpr long kPages = 3 * (244l << 20) / 4096;  // the three rounds' tensors
  // The user's own malloc tunables rule.
  setenv("MALLOC_TOP_PAD_", "0", 1);
  EXPECT_FALSE(keep_freed_memory());
  unsetenv("MALLOC_TOP_PAD_");
  const char* tunables = std::getenv("GLIBC_TUNABLES");
  if (tunables != nullptr && std::string(tunables).find("glibc.malloc.") != std::string::npos) {
    GTEST_SKIP() << "GLIBC_TUNABLES sets malloc tunables: the process keeps them";
  }
  EXPECT_NE(runtime_summary().find("freed memory left to the allocator's own policy"), std::string::npos)
      << runtime_summary();
  // glibc's default: the blocks above its mmap threshold (32 MiB at most) are mapped afresh, 233 of
  // the 244 MiB of a round.
  const long returned = faults_of_three_rounds();
  if (returned < kPages / 8) {
    GTEST_SKIP() << "fresh mappings fault in " << returned << " times for " << kPages
                 << " pages here (transparent huge pages?): the two policies cannot be told apart";
  }
  EXPECT_GT(returned, kPages / 2);
  init_runtime({0, "cpu", /*keep_freed_memory=*/true});
  EXPECT_TRUE(keep_freed_memory());
  // Measured: ~181,000 faults by default and ~1,800 kept over the three rounds; one run of a single
  // round took 8,192 kept (a 32 MiB extension of the heap, where a freed block was a few bytes short
  // of the next aligned request) against ~61,700.
  const long kept = faults_of_three_rounds();
  std::cout << "page faults over three rounds: " << returned << " by default, " << kept << " kept\n";
  EXPECT_LT(kept, returned / 4) << "freed memory returned to the OS: " << kept << " faults, " << returned
                                << " under glibc's default";
  EXPECT_NE(runtime_summary().find("freed memory kept in the heap"), std::string::npos) << runtime_summary();
#endif
}

// The autocast flags are thread-local state that exists without a GPU: a guard must hand back what
// it found (enabled or not, and the dtype), so that guards nest.
TEST(Compat, CudaAutocastGuardRestoresThePreviousState) {
  ASSERT_FALSE(compat::cuda_autocast_enabled());
  {
    compat::CudaAutocastGuard outer(true, at::kHalf);
    EXPECT_TRUE(compat::cuda_autocast_enabled());
    EXPECT_EQ(compat::cuda_autocast_dtype(), at::kHalf);
    {
      compat::CudaAutocastGuard inner(true, at::kBFloat16);
      EXPECT_EQ(compat::cuda_autocast_dtype(), at::kBFloat16);
    }
    EXPECT_TRUE(compat::cuda_autocast_enabled()) << "the inner guard turned the outer one's autocast off";
    EXPECT_EQ(compat::cuda_autocast_dtype(), at::kHalf);
    {
      compat::CudaAutocastGuard off(false);
      EXPECT_TRUE(compat::cuda_autocast_enabled());  // a disabled guard does nothing
    }
  }
  EXPECT_FALSE(compat::cuda_autocast_enabled());
}

TEST(Compat, VersionMacroMatchesHeader) {
  EXPECT_TRUE(TRIG_TORCH_VERSION_AT_LEAST(1, 13));
  EXPECT_FALSE(TRIG_TORCH_VERSION_AT_LEAST(99, 0));
  EXPECT_EQ(compat::kHasScaledDotProductAttention, TORCH_VERSION_MAJOR >= 2);
}


#if defined(TRIG_INFO_EXE) && defined(TRIG_CONFIGURED_TORCH_VERSION)
// The LibTorch CMake configured is the one the tools run on: a build that silently picked another
// install (Debian's 1.13 next to the pinned 2.x) fails here.
TEST(Runtime, TrigInfoReportsTheConfiguredLibTorch) {
  const std::string configured = TRIG_CONFIGURED_TORCH_VERSION;
  EXPECT_EQ(std::string(TORCH_VERSION).rfind(configured, 0), 0u)
      << "compiled against " << TORCH_VERSION << ", configured " << configured;
  if (std::string(TRIG_LIBTORCH_CHOICE) == "venv") {
    EXPECT_EQ(configured, TRIG_TORCH_PIN) << "the venv's torch is not the pinned version";
  }
  const std::string cmd = std::string(TRIG_INFO_EXE) + " --no-blas-check 2>&1";
  FILE* pipe = popen(cmd.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  std::string out;
  char buf[512];
  while (fgets(buf, sizeof buf, pipe) != nullptr) out += buf;
  ASSERT_EQ(pclose(pipe), 0) << out;
  EXPECT_NE(out.find("LibTorch " + configured + " ("), std::string::npos) << out;
  const bool cuda_build = std::string(TRIG_TORCH_CUDA_BUILD) == "ON";
  EXPECT_EQ(out.find(cuda_build ? "CUDA " : "CPU build") != std::string::npos, true) << out;
  EXPECT_EQ(torch_built_with_cuda(), cuda_build);
  const std::string kernel = TRIG_TORCH_VERSION_AT_LEAST(2, 0) ? "attention kernel sdpa" : "attention kernel chunked";
  EXPECT_NE(out.find(kernel), std::string::npos) << out;
}
#endif

}  // namespace trig
