// Winograd F(4×4, 3×3): values against a float64 direct convolution over awkward shapes (tiles
// cut by the image border, images smaller than a tile, one channel), block sizes, memory formats,
// gradients against at::conv2d's, the errors, and the profiler's count.

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <gtest/gtest.h>

#include <dlfcn.h>

#include <tuple>
#include <vector>

#include "trig/core/profiling.h"
#include "trig/model/winograd.h"

namespace trig::model {
namespace {

// Largest and RMS error of `y` against the float64 reference, relative to the reference's largest
// and RMS magnitude.
std::pair<double, double> relative_errors(const at::Tensor& y, const at::Tensor& reference) {
  const auto e = (y.to(at::kDouble) - reference).abs();
  return {e.max().item<double>() / reference.abs().max().item<double>(),
          e.pow(2).mean().sqrt().item<double>() / reference.pow(2).mean().sqrt().item<double>()};
}

at::Tensor reference_conv(const at::Tensor& x, const at::Tensor& w, const at::Tensor& b) {
  return at::conv2d(x.to(at::kDouble), w.to(at::kDouble), b.defined() ? b.to(at::kDouble) : at::Tensor(), 1, 1);
}

}  // namespace

TEST(Winograd, MatchesTheDirectConvolutionOnAwkwardShapes) {
  at::manual_seed(0);
  // {N, C, K, H, W, bias}: borders that cut tiles, images smaller than one 4×4 tile, C = K = 1.
  const std::vector<std::tuple<int64_t, int64_t, int64_t, int64_t, int64_t, bool>> cases{
      {2, 16, 24, 9, 13, true}, {1, 64, 64, 21, 37, false}, {3, 5, 7, 1, 1, true}, {1, 3, 2, 2, 3, true},
      {1, 1, 1, 8, 8, false},   {2, 32, 16, 4, 5, true},    {1, 128, 32, 17, 6, true}};
  for (const auto& [n, c, k, h, w, with_bias] : cases) {
    const auto x = at::randn({n, c, h, w});
    const auto weight = at::randn({k, c, 3, 3}) * std::sqrt(2.0 / (9.0 * c));
    const auto bias = with_bias ? at::randn({k}) : at::Tensor();
    const auto y = winograd_conv3x3_forward(x, weight, bias);
    ASSERT_EQ(y.sizes(), (std::vector<int64_t>{n, k, h, w}));
    EXPECT_TRUE(y.is_contiguous(at::MemoryFormat::ChannelsLast));
    const auto reference = reference_conv(x, weight, bias);
    const auto [worst, rms] = relative_errors(y, reference);
    const auto [direct_worst, direct_rms] = relative_errors(at::conv2d(x, weight, bias, 1, 1), reference);
    // Measured: worst ≤ 1.4e-5, RMS ≤ 2e-6 (direct: 3e-6 / 1e-6). A wrong transform entry is O(1).
    EXPECT_LT(worst, 3e-5) << n << "x" << c << "x" << h << "x" << w << " -> " << k << " (direct " << direct_worst << ")";
    EXPECT_LT(rms, 1e-5) << n << "x" << c << "x" << h << "x" << w << " -> " << k << " (direct " << direct_rms << ")";
  }
}

TEST(Winograd, BlockSizeAndInputLayoutDoNotChangeTheResult) {
  at::manual_seed(1);
  const auto x = at::randn({2, 24, 11, 14}), weight = at::randn({20, 24, 3, 3}) * 0.1, bias = at::randn({20});
  const auto y = winograd_conv3x3_forward(x, weight, bias);
  // Blocks of 1 and 7 tiles (the image has 2·3·4 = 24), and the last block partial. The block size is
  // the products' row count, for which BLAS may pick another kernel and summation order: MKL on an
  // AVX-512 Xeon differs by 2.5e-6 of the largest output at one tile per block. A tile misplaced
  // between blocks is off by O(1).
  const double scale = y.abs().max().item<double>();
  for (int64_t block : {1, 7, 24, 1000}) {
    const double worst = (winograd_conv3x3_forward(x, weight, bias, block) - y).abs().max().item<double>();
    EXPECT_LT(worst, 1e-5 * scale) << "block " << block;
  }
  EXPECT_TRUE(at::equal(winograd_conv3x3_forward(x.contiguous(at::MemoryFormat::ChannelsLast), weight, bias), y));
  // A strided view (every other column of a wider map) is read through its strides.
  const auto wide = at::randn({2, 24, 11, 28});
  const auto view = wide.slice(3, 0, 28, 2);
  EXPECT_TRUE(at::allclose(winograd_conv3x3_forward(view, weight, bias), winograd_conv3x3_forward(view.contiguous(), weight, bias)));
}

TEST(Winograd, GradientsAreThoseOfTheDirectConvolution) {
  at::manual_seed(2);
  for (const auto& [c, k] : std::vector<std::pair<int64_t, int64_t>>{{12, 8}, {32, 64}}) {
    const auto x0 = at::randn({2, c, 9, 10}), w0 = at::randn({k, c, 3, 3}) * 0.2, b0 = at::randn({k});
    const auto probe = at::randn({2, k, 9, 10});
    auto grads = [&](bool winograd) {
      auto x = x0.clone().requires_grad_(true), w = w0.clone().requires_grad_(true), b = b0.clone().requires_grad_(true);
      const auto y = winograd ? winograd_conv3x3(x, w, b) : at::conv2d(x, w, b, 1, 1);
      (y * probe).sum().backward();
      return std::vector<at::Tensor>{x.grad(), w.grad(), b.grad()};
    };
    const auto expected = grads(false), got = grads(true);
    for (size_t i = 0; i < 3; ++i) {
      ASSERT_TRUE(got[i].defined()) << i;
      const double scale = expected[i].abs().max().item<double>();
      EXPECT_LT((got[i] - expected[i]).abs().max().item<double>(), 3e-5 * scale) << c << " -> " << k << ", gradient " << i;
    }
  }
  EXPECT_TRUE(winograd_conv3x3_pays_off(64, 32));
  EXPECT_FALSE(winograd_conv3x3_pays_off(32, 64));
  at::manual_seed(3);
  const auto x0 = at::randn({2, 12, 9, 10}), w0 = at::randn({8, 12, 3, 3}) * 0.2;
  // Without a bias, and with the weight frozen: only the input's gradient is formed.
  auto x = x0.clone().requires_grad_(true);
  winograd_conv3x3(x, w0, {}).sum().backward();
  auto x_direct = x0.clone().requires_grad_(true);
  at::conv2d(x_direct, w0, {}, 1, 1).sum().backward();
  EXPECT_TRUE(at::allclose(x.grad(), x_direct.grad(), 1e-5, 1e-5));
}

TEST(Winograd, RejectsWhatItCannotCompute) {
  const auto w = at::randn({4, 3, 3, 3});
  EXPECT_FALSE(winograd_conv3x3_applies(at::randn({1, 3, 8, 8}, at::kDouble), w));
  EXPECT_FALSE(winograd_conv3x3_applies(at::randn({1, 3, 8, 8}), at::randn({4, 3, 5, 5})));
  EXPECT_FALSE(winograd_conv3x3_applies(at::randn({1, 2, 8, 8}), w));
  EXPECT_FALSE(winograd_conv3x3_applies(at::randn({3, 8, 8}), w));
  EXPECT_TRUE(winograd_conv3x3_applies(at::randn({1, 3, 8, 8}), w));
  try {
    (void)winograd_conv3x3_forward(at::randn({1, 3, 8, 8}, at::kDouble), w, {});
    FAIL() << "expected an error";
  } catch (const c10::Error& e) {
    EXPECT_NE(std::string(e.what()).find("CPU float32"), std::string::npos) << e.what();
  }
  EXPECT_THROW((void)winograd_conv3x3_forward(at::randn({1, 3, 8, 8}), w, at::randn({5})), c10::Error);
}

TEST(Winograd, LeavesOpenBlasThreadSettingAsItFoundIt) {
  // Under OpenBLAS (LibTorch 1.13 on Debian) the kernel runs its products from the calling thread in
  // waves instead of changing OpenBLAS's process-wide thread count (unsafe while other threads are
  // inside BLAS); the count must be what it was, or every later GEMM of the process would change.
  const auto get = reinterpret_cast<int (*)()>(dlsym(RTLD_DEFAULT, "openblas_get_num_threads"));
  const auto set = reinterpret_cast<void (*)(int)>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"));
  if (get == nullptr || set == nullptr) GTEST_SKIP() << "OpenBLAS is not loaded (LibTorch with MKL)";
  // Two threads on both sides, or the kernel's old toggle (only from 2 threads up) would not show.
  const int threads = at::get_num_threads(), blas = get();
  at::set_num_threads(2);
  set(2);
  const auto x = at::randn({2, 64, 20, 24}), w = at::randn({32, 64, 3, 3}), b = at::randn({32});
  const auto y = winograd_conv3x3_forward(x, w, b);
  EXPECT_EQ(get(), 2);
  // The waves path (no MKL) computes the same convolution: the bounds of the awkward-shapes test,
  // against the float64 reference (an elementwise allclose fails near zero outputs, where Winograd's
  // absolute error of ~1e-4 at these unscaled weights exceeds 1e-4 + 1e-4·|y|).
  const auto [worst, rms] = relative_errors(y, reference_conv(x, w, b));
  EXPECT_LT(worst, 3e-5);
  EXPECT_LT(rms, 1e-5);
  set(blas);
  at::set_num_threads(threads);
}

TEST(Winograd, ThePartProfilerCountsItAsTheDirectConvolution) {
  const auto x = at::randn({2, 8, 9, 11}), w = at::randn({4, 8, 3, 3});
  PartProfiler profiler(/*count_flops=*/true);
  {
    TRIG_PART("winograd");
    (void)winograd_conv3x3_forward(x, w, {});
  }
  const auto parts = profiler.parts();
  ASSERT_EQ(parts.count("winograd"), 1u);
  // 2·N·|w|·H·W, as for at::conv2d; the 36 products inside are not counted again.
  EXPECT_DOUBLE_EQ(parts.at("winograd").flops, 2.0 * 2 * 4 * 8 * 9 * 9 * 11);
}

}  // namespace trig::model
