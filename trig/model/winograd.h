#pragma once
// 3×3 convolution (stride 1, padding 1, dilation 1, one group) by Winograd's minimal filtering
// F(4×4, 3×3) (Lavin & Gray, "Fast Algorithms for Convolutional Neural Networks", CVPR 2016): each
// 4×4 output tile costs 36 multiplications per (C_in, C_out) pair instead of 144, so the matrix
// work is a quarter of a direct convolution's. The DPT heads are ~88 % such convolutions
// (docs/benchmarks.md), which makes this the head's main lever on a CPU.
//
// Shapes: input [N, C, H, W], weight [K, C, 3, 3], bias [K] or undefined -> output [N, K, H, W] in
// channels-last memory (NHWC strides). CPU float32 only; the numbers equal at::conv2d's up to float
// rounding (measured relative RMS error ~2e-6 against a float64 reference, about twice a direct
// convolution's; tests/model/winograd_test.cpp).

#include <ATen/core/Tensor.h>

namespace trig::model {

// Whether winograd_conv3x3 computes this convolution: CPU float32 input and weight, weight [K, C, 3, 3].
bool winograd_conv3x3_applies(const at::Tensor& input, const at::Tensor& weight);

// Whether Winograd beats oneDNN's direct convolution at these channel counts on the CPUs measured
// (trig_bench conv3x3, docs/benchmarks.md run 4): from 64 input and 32 output channels. Below that
// the transforms cost more than the products they save.
bool winograd_conv3x3_pays_off(int64_t in_channels, int64_t out_channels);

// The convolution, differentiable in input, weight and bias. The backward is ATen's
// convolution_backward of the same direct convolution. (The input's gradient is itself a 3×3
// convolution, but routing it through Winograd made the backward slower: docs/benchmarks.md run 4.)
at::Tensor winograd_conv3x3(const at::Tensor& input, const at::Tensor& weight, const at::Tensor& bias);


// The forward kernel alone (no autograd), for tests and benchmarks. `tiles_per_block`: output tiles
// transformed and multiplied together by one thread (<= 0: the default).
at::Tensor winograd_conv3x3_forward(const at::Tensor& input, const at::Tensor& weight, const at::Tensor& bias,
                                    int64_t tiles_per_block = 0);

}  // namespace trig::model
