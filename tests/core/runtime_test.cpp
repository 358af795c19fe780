#include <ATen/Parallel.h>
#include <ATen/Context.h>
#include <gtest/gtest.h>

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

}  // namespace trig
