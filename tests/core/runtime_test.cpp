#include <ATen/Parallel.h>
#include <ATen/Context.h>
#include <gtest/gtest.h>
#include <torch/version.h>

#include <cstdio>
#include <string>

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
