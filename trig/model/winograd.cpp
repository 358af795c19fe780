#include "trig/model/winograd.h"

#include "trig/core/simd.h"

#include <ATen/ATen.h>
#include <ATen/Config.h>
#include <ATen/Parallel.h>
#include <ATen/record_function.h>
#include <torch/csrc/autograd/custom_function.h>


#include <algorithm>
#include <cstring>
#include <vector>

namespace trig::model {
namespace {

// F(4×4, 3×3) with the interpolation points 0, ±1, ±2, ∞ (Lavin & Gray 2016, §4.2):
// Y = Aᵀ [(G g Gᵀ) ⊙ (Bᵀ d B)] A over 6×6 input tiles d that overlap by 2.
constexpr int kTile = 6;    // input tile side
constexpr int kOut = 4;     // output tile side
constexpr int kPoints = kTile * kTile;
constexpr double kG[kTile][3] = {{1.0 / 4, 0, 0},
                                 {-1.0 / 6, -1.0 / 6, -1.0 / 6},
                                 {-1.0 / 6, 1.0 / 6, -1.0 / 6},
                                 {1.0 / 24, 1.0 / 12, 1.0 / 6},
                                 {1.0 / 24, -1.0 / 12, 1.0 / 6},
                                 {0, 0, 1}};

// The transforms run along the channels, which are contiguous in NHWC memory, so every line below
// is a vector loop. They are compiled for AVX2 as well, picked at load time where the CPU has it.
// at::parallel_for needs this file built with OpenMP (trig/CMakeLists.txt); without, it runs serially.
// One 1-D input transform o = Bᵀ d of six channel vectors d_i = d + i·ds into o_i = o + i·os.
TRIG_SIMD_CLONES void input_transform_1d(const float* __restrict__ d, int64_t ds, float* __restrict__ o, int64_t os,
                                           int64_t channels) {
  const float *d0 = d, *d1 = d + ds, *d2 = d + 2 * ds, *d3 = d + 3 * ds, *d4 = d + 4 * ds, *d5 = d + 5 * ds;
  float *o0 = o, *o1 = o + os, *o2 = o + 2 * os, *o3 = o + 3 * os, *o4 = o + 4 * os, *o5 = o + 5 * os;
  TRIG_NO_ALIAS_LOOP  // the six outputs are disjoint runs
  for (int64_t c = 0; c < channels; ++c) {
    const float a = d1[c], b = d2[c], e = d3[c], f = d4[c];
    o0[c] = 4.0f * d0[c] - 5.0f * b + f;
    o1[c] = -4.0f * (a + b) + (e + f);
    o2[c] = 4.0f * (a - b) - (e - f);
    o3[c] = 2.0f * (e - a) + (f - b);
    o4[c] = 2.0f * (a - e) + (f - b);
    o5[c] = 4.0f * a - 5.0f * e + d5[c];
  }
}

// One 1-D output transform o = Aᵀ m + bias of six vectors m_i = m + i·ms into four o_i = o + i·os.
// `bias` is never null (zeros where there is none): a conditional load here became a masked vector
// load, which took 86 % of this function's time on the AMD EPYC of docs/benchmarks.md.
TRIG_SIMD_CLONES void output_transform_1d(const float* __restrict__ m, int64_t ms, float* __restrict__ o, int64_t os,
                                            int64_t channels, const float* __restrict__ bias) {
  const float *m0 = m, *m1 = m + ms, *m2 = m + 2 * ms, *m3 = m + 3 * ms, *m4 = m + 4 * ms, *m5 = m + 5 * ms;
  float *o0 = o, *o1 = o + os, *o2 = o + 2 * os, *o3 = o + 3 * os;
  TRIG_NO_ALIAS_LOOP  // the four outputs are disjoint runs
  for (int64_t c = 0; c < channels; ++c) {
    const float p = m1[c] + m2[c], q = m1[c] - m2[c], r = m3[c] + m4[c], s = m3[c] - m4[c];
    const float b = bias[c];
    o0[c] = m0[c] + p + r + b;
    o1[c] = q + 2.0f * s + b;
    o2[c] = p + 4.0f * r + b;
    o3[c] = q + 8.0f * s + m5[c] + b;
  }
}

// G g Gᵀ for every (k, c), as one product with G ⊗ G in float64: [K, C, 3, 3] -> [36, C, K] float32.
at::Tensor transform_weight(const at::Tensor& weight) {
  const int64_t k = weight.size(0), c = weight.size(1);
  const auto gg = at::empty({kPoints, 9}, weight.options().dtype(at::kDouble));
  auto acc = gg.accessor<double, 2>();
  for (int i = 0; i < kTile; ++i)
    for (int j = 0; j < kTile; ++j)
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) acc[i * kTile + j][a * 3 + b] = kG[i][a] * kG[j][b];
  const auto u = at::matmul(gg, weight.reshape({k * c, 9}).to(at::kDouble).t());  // [36, K·C]
  return u.view({kPoints, k, c}).transpose(1, 2).to(at::kFloat).contiguous();
}

// Where the products run. MKL runs single-threaded inside an OpenMP region by itself, so each thread
// multiplies its own blocks (transform, multiply, transform back: the data stays in its cache).
// OpenBLAS's pthreads build (Debian's, under LibTorch 1.13) serialises calls made from several threads
// at once, which halved the kernel's speed there (trig_bench conv3x3: 0.142 s against 0.083 s with
// OPENBLAS_NUM_THREADS=1); its thread count is process-wide and not safe to change while another thread
// may be inside BLAS (the loader's threads), so it is never touched. Instead, without MKL the tiles go
// in waves of one block per thread: the threads transform a wave's input tiles, the calling thread
// runs its 36 products once (threaded by the BLAS itself), and the threads transform the results back.
constexpr bool kProductsPerThread = AT_MKL_ENABLED();

// Tiles per block: enough for the 36 products to run near the machine's matrix rate (M >= 128 rows;
// docs/benchmarks.md), and the same number of blocks for every thread.
int64_t tiles_per_block_for(int64_t tiles, int64_t requested) {
  if (requested > 0) return requested;
  constexpr int64_t kTarget = 128;
  const int64_t threads = std::max(1, at::get_num_threads());
  const int64_t per_thread = std::max<int64_t>(1, (tiles + threads * kTarget - 1) / (threads * kTarget));
  const int64_t blocks = threads * per_thread;
  return std::max<int64_t>(1, (tiles + blocks - 1) / blocks);
}

// The backward of both autograd functions below: ATen's gradients of the direct convolution.
torch::autograd::variable_list backward_of(torch::autograd::AutogradContext* ctx, const at::Tensor& grad,
                                           bool has_bias) {
  const auto saved = ctx->get_saved_variables();
  const auto& input = saved[0];
  const auto& weight = saved[1];
  const std::vector<int64_t> bias_sizes{weight.size(0)};
  auto [grad_input, grad_weight, grad_bias] = at::convolution_backward(
      grad, input, weight, has_bias ? at::OptionalIntArrayRef(bias_sizes) : c10::nullopt, {1, 1}, {1, 1}, {1, 1},
      /*transposed=*/false, {0, 0}, /*groups=*/1,
      {ctx->needs_input_grad(0), ctx->needs_input_grad(1), has_bias && ctx->needs_input_grad(2)});
  if (has_bias) return {grad_input, grad_weight, grad_bias};
  return {grad_input, grad_weight};
}

// Two functions because an autograd function's tensor inputs must be defined.
struct WinogradConv3x3WithBias : public torch::autograd::Function<WinogradConv3x3WithBias> {
  static at::Tensor forward(torch::autograd::AutogradContext* ctx, const at::Tensor& input, const at::Tensor& weight,
                            const at::Tensor& bias) {
    ctx->save_for_backward({input, weight});
    return winograd_conv3x3_forward(input, weight, bias);
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    return backward_of(ctx, grads[0], /*has_bias=*/true);
  }
};

struct WinogradConv3x3WithoutBias : public torch::autograd::Function<WinogradConv3x3WithoutBias> {
  static at::Tensor forward(torch::autograd::AutogradContext* ctx, const at::Tensor& input, const at::Tensor& weight) {
    ctx->save_for_backward({input, weight});
    return winograd_conv3x3_forward(input, weight, {});
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    return backward_of(ctx, grads[0], /*has_bias=*/false);
  }
};

}  // namespace

bool winograd_conv3x3_applies(const at::Tensor& input, const at::Tensor& weight) {
  return input.defined() && weight.defined() && input.device().is_cpu() && weight.device().is_cpu() &&
         input.scalar_type() == at::kFloat && weight.scalar_type() == at::kFloat && input.dim() == 4 &&
         weight.dim() == 4 && weight.size(2) == 3 && weight.size(3) == 3 && input.size(1) == weight.size(1);
}

bool winograd_conv3x3_pays_off(int64_t in_channels, int64_t out_channels) {
  return in_channels >= 64 && out_channels >= 32;
}

at::Tensor winograd_conv3x3_forward(const at::Tensor& input, const at::Tensor& weight, const at::Tensor& bias,
                                    int64_t tiles_per_block) {
  TORCH_CHECK(winograd_conv3x3_applies(input, weight), "winograd_conv3x3: expected CPU float32 input [N, C, H, W] and "
              "weight [K, C, 3, 3], got ", input.sizes(), " ", input.scalar_type(), " and ", weight.sizes(), " ",
              weight.scalar_type());
  const int64_t n = input.size(0), c = input.size(1), h = input.size(2), w = input.size(3), k = weight.size(0);
  TORCH_CHECK(!bias.defined() || (bias.dim() == 1 && bias.size(0) == k && bias.scalar_type() == at::kFloat &&
                                  bias.device().is_cpu()),
              "winograd_conv3x3: bias must be CPU float32 [", k, "], got ", bias.sizes());
  // Counted by PartProfiler as the direct convolution it replaces.
  RECORD_FUNCTION("trig::winograd_conv3x3", std::vector<c10::IValue>({input, weight}));
  at::NoGradGuard no_grad;

  const auto x = input.contiguous(at::MemoryFormat::ChannelsLast);
  auto y = at::empty({n, k, h, w}, input.options().memory_format(at::MemoryFormat::ChannelsLast));
  if (y.numel() == 0) return y;
  if (c == 0) return bias.defined() ? y.copy_(bias.view({1, k, 1, 1})) : y.zero_();
  const auto u = transform_weight(weight);
  const auto b = bias.defined() ? bias.contiguous() : at::Tensor();

  const int64_t tiles_h = (h + kOut - 1) / kOut, tiles_w = (w + kOut - 1) / kOut;
  const int64_t tiles = n * tiles_h * tiles_w;
  const int64_t block = tiles_per_block_for(tiles, tiles_per_block);
  const int64_t blocks = (tiles + block - 1) / block;
  const float* xp = x.data_ptr<float>();
  const std::vector<float> zeros(k, 0.0f);
  const float* bp = bias.defined() ? b.data_ptr<float>() : zeros.data();
  float* yp = y.data_ptr<float>();

  // Input tiles [t0, t0 + count) -> V[t][ij] = (Bᵀ d B)_ij, tile-major V [count, 36, C] at vp: a tile's
  // transform reads or writes one contiguous run, and the 36 products see V as [36, count, C] with row
  // stride 36·C. `tile` and `rows` are scratch of 36·C floats.
  const auto input_tiles = [&](int64_t t0, int64_t count, float* vp, float* tile, float* rows) {
    for (int64_t t = 0; t < count; ++t) {
      const int64_t id = t0 + t, img = id / (tiles_h * tiles_w), ty = (id / tiles_w) % tiles_h, tx = id % tiles_w;
      const int64_t y0 = ty * kOut - 1, x0 = tx * kOut - 1;
      const float* d = nullptr;
      int64_t row_stride = kTile * c;
      if (y0 >= 0 && x0 >= 0 && y0 + kTile <= h && x0 + kTile <= w) {
        d = xp + ((img * h + y0) * w + x0) * c;  // inside the image: read it in place
        row_stride = w * c;
      } else {  // on the border: a zero-padded copy
        for (int r = 0; r < kTile; ++r) {
          float* dst = tile + r * kTile * c;
          const int64_t yy = y0 + r;
          const int64_t lo = std::max<int64_t>(0, -x0), hi = std::min<int64_t>(kTile, w - x0);
          if (yy < 0 || yy >= h || hi <= lo) {
            std::memset(dst, 0, sizeof(float) * kTile * c);
            continue;
          }
          std::memset(dst, 0, sizeof(float) * lo * c);
          std::memcpy(dst + lo * c, xp + ((img * h + yy) * w + x0 + lo) * c, sizeof(float) * (hi - lo) * c);
          std::memset(dst + hi * c, 0, sizeof(float) * (kTile - hi) * c);
        }
        d = tile;
      }
      for (int col = 0; col < kTile; ++col)  // along the rows of the tile
        input_transform_1d(d + col * c, row_stride, rows + col * c, kTile * c, c);
      float* vt = vp + t * kPoints * c;
      for (int r = 0; r < kTile; ++r)  // along its columns, straight into V
        input_transform_1d(rows + r * kTile * c, c, vt + r * kTile * c, c, c);
    }
  };
  // M [count, 36, K] at mp -> output tiles Aᵀ M A + bias. `out` and `pixels` are scratch of 24·K and
  // 16·K floats.
  const auto output_tiles = [&](int64_t t0, int64_t count, const float* mp, float* out, float* pixels) {
    for (int64_t t = 0; t < count; ++t) {
      const int64_t id = t0 + t, img = id / (tiles_h * tiles_w), ty = (id / tiles_w) % tiles_h, tx = id % tiles_w;
      const float* mt = mp + t * kPoints * k;
      for (int col = 0; col < kTile; ++col)
        output_transform_1d(mt + col * k, kTile * k, out + col * k, kTile * k, k, zeros.data());
      const int64_t oy = ty * kOut, ox = tx * kOut;
      if (oy + kOut <= h && ox + kOut <= w) {  // a whole tile: straight into the output
        for (int r = 0; r < kOut; ++r)
          output_transform_1d(out + r * kTile * k, k, yp + ((img * h + oy + r) * w + ox) * k, k, k, bp);
        continue;
      }
      for (int r = 0; r < kOut; ++r) output_transform_1d(out + r * kTile * k, k, pixels + r * kOut * k, k, k, bp);
      for (int r = 0; r < kOut && oy + r < h; ++r) {
        const int64_t valid = std::min<int64_t>(kOut, w - ox);
        std::memcpy(yp + ((img * h + oy + r) * w + ox) * k, pixels + r * kOut * k, sizeof(float) * valid * k);
      }
    }
  };
  // M[·][ij] = V[·][ij] · U[ij]: 36 products [count, C] × [C, K].
  const auto products = [&](at::Tensor& v, at::Tensor& m, int64_t count) {
    auto mt = m.narrow(0, 0, count).transpose(0, 1);
    at::bmm_out(mt, v.narrow(0, 0, count).transpose(0, 1), u);
  };
  const auto opts = x.options().memory_format(at::MemoryFormat::Contiguous);

  if (kProductsPerThread) {
    // Each thread takes whole blocks: transform a block's input tiles, multiply, transform back.
    at::parallel_for(0, blocks, 1, [&](int64_t first, int64_t last) {
      // The products below are part of this call: the profiler must not see them as calls of their own.
      at::RecordFunctionGuard no_record(false);
      at::NoGradGuard no_grad_here;
      auto v = at::empty({block, kPoints, c}, opts);
      auto m = at::empty({block, kPoints, k}, opts);
      std::vector<float> tile(kPoints * c), rows(kPoints * c), out(kOut * kTile * k), pixels(kOut * kOut * k);
      for (int64_t blk = first; blk < last; ++blk) {
        const int64_t t0 = blk * block, count = std::min(block, tiles - t0);
        input_tiles(t0, count, v.data_ptr<float>(), tile.data(), rows.data());
        products(v, m, count);
        output_tiles(t0, count, m.data_ptr<float>(), out.data(), pixels.data());
      }
    });
    return y;
  }
  // Waves of one block per thread; the products from this thread only.
  const int64_t wave = std::max(1, at::get_num_threads()) * block;
  auto v = at::empty({std::min(wave, tiles), kPoints, c}, opts);
  auto m = at::empty({std::min(wave, tiles), kPoints, k}, opts);
  float* vp = v.data_ptr<float>();
  const float* mp = m.data_ptr<float>();
  for (int64_t w0 = 0; w0 < tiles; w0 += wave) {
    const int64_t count = std::min(wave, tiles - w0);
    const int64_t wave_blocks = (count + block - 1) / block;
    at::parallel_for(0, wave_blocks, 1, [&](int64_t first, int64_t last) {
      std::vector<float> tile(kPoints * c), rows(kPoints * c);
      for (int64_t blk = first; blk < last; ++blk) {
        const int64_t t = blk * block;
        input_tiles(w0 + t, std::min(block, count - t), vp + t * kPoints * c, tile.data(), rows.data());
      }
    });
    {
      at::RecordFunctionGuard no_record(false);
      products(v, m, count);
    }
    at::parallel_for(0, wave_blocks, 1, [&](int64_t first, int64_t last) {
      std::vector<float> out(kOut * kTile * k), pixels(kOut * kOut * k);
      for (int64_t blk = first; blk < last; ++blk) {
        const int64_t t = blk * block;
        output_tiles(w0 + t, std::min(block, count - t), mp + t * kPoints * k, out.data(), pixels.data());
      }
    });
  }
  return y;
}

at::Tensor winograd_conv3x3(const at::Tensor& input, const at::Tensor& weight, const at::Tensor& bias) {
  if (bias.defined()) return WinogradConv3x3WithBias::apply(input, weight, bias);
  return WinogradConv3x3WithoutBias::apply(input, weight);
}

}  // namespace trig::model
