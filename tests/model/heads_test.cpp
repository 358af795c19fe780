// Camera head and DPT head: key/shape parity with VGGT-1B, hand-computed values for the quirks that
// matter for parity (in-place ReLU, UV embedding, align_corners, pre-activation pose sum), and the
// official golden outputs of vggt_small (ParityHeadGolden).

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/nn/modules/linear.h>

#include <cmath>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "tests/support/shared_data.h"
#include "trig/io/safetensors.h"
#include "trig/model/camera_head.h"
#include "trig/model/dpt_head.h"
#include "trig/core/profiling.h"

namespace trig::model {
namespace {

using Rows = std::vector<std::pair<std::string, std::string>>;  // key, shape "AxB"

std::string shape_string(at::IntArrayRef sizes) {
  std::string s;
  for (size_t i = 0; i < sizes.size(); ++i) s += (i ? "x" : "") + std::to_string(sizes[i]);
  return s;
}

Rows module_rows(const torch::nn::Module& m) {
  Rows rows;
  for (const auto& p : m.named_parameters()) rows.emplace_back(p.key(), shape_string(p.value().sizes()));
  for (const auto& b : m.named_buffers()) rows.emplace_back(b.key(), shape_string(b.value().sizes()));
  return rows;
}

Rows tsv_rows(const std::filesystem::path& path, const std::string& prefix) {
  std::ifstream in(path);
  EXPECT_TRUE(in.good()) << path;
  Rows rows;
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(prefix, 0) != 0) continue;
    const auto tab = line.find('\t');
    rows.emplace_back(line.substr(prefix.size(), tab - prefix.size()), line.substr(tab + 1));
  }
  return rows;
}

int64_t count_from_rows(const Rows& rows) {
  int64_t total = 0;
  for (const auto& [key, shape] : rows) {
    int64_t n = 1;
    std::stringstream ss(shape);
    std::string dim;
    while (std::getline(ss, dim, 'x')) n *= std::stoll(dim);
    total += n;
  }
  return total;
}

void expect_same_rows(const Rows& expected, const Rows& actual) {
  // As maps first (clear messages), then the order (state-dict order, as the official module).
  const std::map<std::string, std::string> e(expected.begin(), expected.end()), a(actual.begin(), actual.end());
  for (const auto& [k, s] : e) {
    auto it = a.find(k);
    if (it == a.end()) {
      ADD_FAILURE() << "missing key " << k;
    } else {
      EXPECT_EQ(it->second, s) << "shape of " << k;
    }
  }
  for (const auto& [k, s] : a) EXPECT_TRUE(e.count(k)) << "unexpected key " << k;
  EXPECT_EQ(expected.size(), actual.size());
  if (e == a) {
    EXPECT_EQ(expected, actual) << "same keys, different order";
  }
}

DptHeadOptions dpt_1b(int64_t output_dim, HeadActivation activation) {
  DptHeadOptions o;
  o.dim_in = 2048;
  o.output_dim = output_dim;
  o.activation = activation;
  return o;
}

double max_abs_diff(const at::Tensor& a, const at::Tensor& b) {
  return (a.to(at::kDouble) - b.to(at::kDouble)).abs().max().item<double>();
}

void expect_close(const at::Tensor& actual, const at::Tensor& expected, double rtol, double atol,
                  const std::string& what) {
  ASSERT_EQ(actual.sizes(), expected.sizes()) << what;
  const auto a = actual.to(at::kDouble), e = expected.to(at::kDouble);
  const auto excess = ((a - e).abs() - (atol + rtol * e.abs())).max().item<double>();
  EXPECT_LE(excess, 0.0) << what << ": max |diff| " << max_abs_diff(a, e) << " (max |expected| "
                         << e.abs().max().item<double>() << ")";
}

void set_(at::Tensor t, const at::Tensor& value) {
  at::NoGradGuard guard;
  t.copy_(value);
}

// ---------------------------------------------------------------------------------------------
// Key / shape parity with VGGT-1B

TEST(ParityHeadKeys, CameraHeadMatchesVggt1b) {
  TRIG_REQUIRE_SHARED(tsv, "golden/vggt1b_state_dict.tsv");
  const auto expected = tsv_rows(tsv, "camera_head.");
  ASSERT_EQ(expected.size(), 69u);
  CameraHead head(CameraHeadOptions{});
  expect_same_rows(expected, module_rows(*head));
  int64_t params = 0;
  for (const auto& p : head->parameters()) params += p.numel();
  EXPECT_EQ(params, count_from_rows(expected));
  EXPECT_EQ(params, 216174610);
}

TEST(ParityHeadKeys, DepthHeadMatchesVggt1b) {
  TRIG_REQUIRE_SHARED(tsv, "golden/vggt1b_state_dict.tsv");
  const auto expected = tsv_rows(tsv, "depth_head.");
  ASSERT_EQ(expected.size(), 62u);
  DptHead head(dpt_1b(2, HeadActivation::kExp));
  expect_same_rows(expected, module_rows(*head));
  int64_t params = 0;
  for (const auto& p : head->parameters()) params += p.numel();
  EXPECT_EQ(params, 32654562);
}

TEST(ParityHeadKeys, PointHeadMatchesVggt1b) {
  TRIG_REQUIRE_SHARED(tsv, "golden/vggt1b_state_dict.tsv");
  const auto expected = tsv_rows(tsv, "point_head.");
  ASSERT_EQ(expected.size(), 62u);
  DptHead head(dpt_1b(4, HeadActivation::kInvLog));
  expect_same_rows(expected, module_rows(*head));
  int64_t params = 0;
  for (const auto& p : head->parameters()) params += p.numel();
  EXPECT_EQ(params, 32654628);
}

// ---------------------------------------------------------------------------------------------
// Golden outputs of the official VGGT classes (vggt_small: float64 forward, f32 weights/outputs)

// Copies every `prefix`-key of the file into the module; fails on a missing, extra or misshapen key.
void load_prefixed(torch::nn::Module& m, const io::SafetensorsFile& file, const std::string& prefix) {
  at::NoGradGuard guard;
  size_t used = 0;
  for (auto& p : m.named_parameters()) {
    const auto key = prefix + p.key();
    ASSERT_TRUE(file.has(key)) << key;
    const auto t = file.tensor(key);
    ASSERT_EQ(t.sizes(), p.value().sizes()) << key;
    p.value().copy_(t);
    ++used;
  }
  size_t in_file = 0;
  for (const auto& k : file.keys()) in_file += k.rfind(prefix, 0) == 0;
  EXPECT_EQ(used, in_file) << "unused " << prefix << " keys in " << file.path();
}

TEST(ParityHeadGolden, CameraHeadMatchesOfficial) {
  TRIG_REQUIRE_SHARED(dir, "golden/vggt_small");
  const auto weights = io::SafetensorsFile::open(dir / "weights.safetensors");
  const auto outputs = io::SafetensorsFile::open(dir / "outputs.safetensors");
  CameraHeadOptions o;
  o.dim_in = 256;
  o.trunk_depth = 2;
  o.num_heads = 4;
  CameraHead head(o);
  load_prefixed(*head, weights, "camera_head.");
  head->eval();
  const auto tokens = outputs.tensor("aggregator_layer3");
  for (auto dtype : {at::kDouble, at::kFloat}) {
    head->to(dtype);
    at::NoGradGuard guard;
    const auto poses = head->forward(tokens.to(dtype));
    ASSERT_EQ(poses.size(), 4u);
    // float64: within the float32 rounding of the golden tokens and outputs (measured max |diff|
    // 1e-7 at |x| ~ 2); float32, the heads' precision: measured 3e-7.
    const double tol = dtype == at::kDouble ? 3e-7 : 2e-5;
    for (int k = 0; k < 4; ++k) {
      expect_close(poses[k], outputs.tensor("pose_enc_iter" + std::to_string(k)), tol, tol,
                   "pose_enc_iter" + std::to_string(k) + (dtype == at::kDouble ? " f64" : " f32"));
    }
    expect_close(poses.back(), outputs.tensor("pose_enc"), tol, tol, "pose_enc");
  }
}

void check_dpt_golden(const std::string& prefix, int64_t output_dim, HeadActivation activation,
                      const std::string& values_key, const std::string& conf_key) {
  TRIG_REQUIRE_SHARED(dir, "golden/vggt_small");
  const auto weights = io::SafetensorsFile::open(dir / "weights.safetensors");
  const auto outputs = io::SafetensorsFile::open(dir / "outputs.safetensors");
  DptHeadOptions o;
  o.dim_in = 256;
  o.features = 32;
  o.out_channels = {24, 48, 96, 96};
  o.intermediate_layer_idx = {0, 1, 2, 3};
  o.output_dim = output_dim;
  o.activation = activation;
  DptHead head(o);
  load_prefixed(*head, weights, prefix);
  head->eval();
  for (auto dtype : {at::kDouble, at::kFloat}) {
    head->to(dtype);
    std::vector<at::Tensor> layers;
    for (int i = 0; i < 4; ++i) layers.push_back(outputs.tensor("aggregator_layer" + std::to_string(i)).to(dtype));
    at::NoGradGuard guard;
    const auto [values, conf] = head->forward(layers, 126, 224, 5);
    // Measured max |diff|: float64 2.6e-7 (float32 rounding of the golden data), float32 6.6e-6.
    const double tol = dtype == at::kDouble ? 3e-7 : 2e-5;
    const std::string tag = dtype == at::kDouble ? " f64" : " f32";
    expect_close(values, outputs.tensor(values_key), tol, tol, prefix + values_key + tag);
    expect_close(conf, outputs.tensor(conf_key), tol, tol, prefix + conf_key + tag);
  }
}

TEST(ParityHeadGolden, DepthHeadMatchesOfficial) {
  check_dpt_golden("depth_head.", 2, HeadActivation::kExp, "depth", "depth_conf");
}

TEST(ParityHeadGolden, PointHeadMatchesOfficial) {
  check_dpt_golden("point_head.", 4, HeadActivation::kInvLog, "world_points", "world_points_conf");
}

// ---------------------------------------------------------------------------------------------
// Camera head

CameraHeadOptions tiny_camera() {
  CameraHeadOptions o;
  o.dim_in = 8;
  o.trunk_depth = 2;
  o.num_heads = 2;
  o.mlp_ratio = 2.0;
  o.init_values = 0.5;
  return o;
}

// Inference runs under NoGradGuard throughout: with grad enabled, layers.cpp's chunked attention
// (the kAuto kernel on LibTorch 1.13) calls _softmax_out, which autograd rejects; the backward test
// below picks the materialised kernel.
TEST(CameraHead, OutputShapes) {
  at::manual_seed(0);
  CameraHead head(tiny_camera());
  at::NoGradGuard guard;
  const auto tokens = at::randn({2, 3, 6, 8});
  const auto poses = head->forward(tokens);
  ASSERT_EQ(poses.size(), 4u);
  for (const auto& p : poses) EXPECT_EQ(p.sizes(), (std::vector<int64_t>{2, 3, 9}));
  EXPECT_EQ(head->forward(tokens, 2).size(), 2u);
  EXPECT_THROW(head->forward(at::randn({2, 3, 6, 7})), c10::Error);
}

// With pose_branch.fc2 weights zero every delta is fc2.bias, so the outputs are known exactly:
// the running sum is (k+1)·bias, translation and quaternion linear (not normalised), FoV relu'd.
TEST(CameraHead, ConstantDeltaKnownValues) {
  at::manual_seed(1);
  CameraHead head(tiny_camera());
  const std::vector<float> bias{0.1f, -0.2f, 0.3f, 0.1f, 0.2f, 0.3f, 0.4f, -0.5f, 0.25f};
  set_(head->pose_branch->fc2->weight, at::zeros_like(head->pose_branch->fc2->weight));
  set_(head->pose_branch->fc2->bias, at::tensor(bias));
  at::NoGradGuard guard;
  const auto poses = head->forward(at::randn({1, 2, 3, 8}));
  for (int k = 0; k < 4; ++k) {
    const auto p = poses[k].reshape({-1, 9});
    for (int64_t row = 0; row < p.size(0); ++row) {
      for (int j = 0; j < 9; ++j) {
        const double raw = (k + 1) * static_cast<double>(bias[j]);
        const double expected = j >= 7 ? std::max(raw, 0.0) : raw;
        EXPECT_NEAR(p[row][j].item<double>(), expected, 1e-6) << "iteration " << k << " component " << j;
      }
    }
    // Quaternion (0.1, 0.2, 0.3, 0.4)·(k+1) keeps its norm √0.3·(k+1): no normalisation.
    EXPECT_NEAR(p[0].narrow(0, 3, 4).norm().item<double>(), std::sqrt(0.3) * (k + 1), 1e-5);
  }
}

enum class PoseVariant { kOfficial, kActivatedFeedback, kActivatedSum };

// The camera head written out with plain ops from the module's parameters (trunk blocks reused:
// Block is tested in layers_test). The two wrong variants exist to show the test can tell them apart.
std::vector<at::Tensor> reference_camera(CameraHeadImpl& h, const at::Tensor& tokens, int iterations,
                                         PoseVariant variant) {
  const int64_t d = h.options().dim_in, b = tokens.size(0), s = tokens.size(1);
  const auto c = at::layer_norm(tokens.select(2, 0), {d}, h.token_norm->weight, h.token_norm->bias, 1e-5);
  const auto modulation = h.poseLN_modulation->ptr<torch::nn::LinearImpl>(1);
  std::vector<at::Tensor> out;
  at::Tensor p;
  for (int it = 0; it < iterations; ++it) {
    at::Tensor input = it == 0 ? h.empty_pose_tokens.expand({b, s, 9}) : p;
    if (it > 0 && variant == PoseVariant::kActivatedFeedback) input = activate_pose_encoding(p);
    const auto e = at::linear(input, h.embed_pose->weight, h.embed_pose->bias);
    const auto m = at::linear(at::silu(e), modulation->weight, modulation->bias);
    const auto shift = m.narrow(-1, 0, d), scale = m.narrow(-1, d, d), gate = m.narrow(-1, 2 * d, d);
    auto x = gate * (at::layer_norm(c, {d}, {}, {}, 1e-6) * (1 + scale) + shift) + c;
    for (size_t i = 0; i < h.trunk->size(); ++i) x = h.trunk->ptr<BlockImpl>(i)->forward(x);
    x = at::layer_norm(x, {d}, h.trunk_norm->weight, h.trunk_norm->bias, 1e-5);
    const auto& mlp = h.pose_branch;
    const auto delta = at::linear(at::gelu(at::linear(x, mlp->fc1->weight, mlp->fc1->bias)), mlp->fc2->weight,
                                  mlp->fc2->bias);
    if (it == 0) {
      p = delta;
    } else {
      p = (variant == PoseVariant::kActivatedSum ? activate_pose_encoding(p) : p) + delta;
    }
    out.push_back(at::cat({p.narrow(-1, 0, 7), at::relu(p.narrow(-1, 7, 2))}, -1));
  }
  return out;
}

void randomise(torch::nn::Module& m, double scale) {
  at::NoGradGuard guard;
  for (auto& p : m.parameters()) p.copy_(at::randn_like(p) * scale);
}

TEST(CameraHead, MatchesReferenceRunningSumIsPreActivation) {
  at::manual_seed(2);
  CameraHead head(tiny_camera());
  randomise(*head, 0.5);
  // Negative FoV deltas: the pre-activation sum goes below zero, where relu'ing it would differ.
  {
    at::NoGradGuard guard;
    head->pose_branch->fc2->bias.narrow(0, 7, 2).fill_(-0.6);
    head->embed_pose->weight.mul_(3.0);  // make the next iteration's input matter
  }
  const auto tokens = at::randn({2, 4, 3, 8});
  at::NoGradGuard guard;
  const auto poses = head->forward(tokens);
  const auto official = reference_camera(*head, tokens, 4, PoseVariant::kOfficial);
  const auto feedback = reference_camera(*head, tokens, 4, PoseVariant::kActivatedFeedback);
  const auto summed = reference_camera(*head, tokens, 4, PoseVariant::kActivatedSum);
  bool clamped = false;
  for (int k = 0; k < 4; ++k) {
    EXPECT_LT(max_abs_diff(poses[k], official[k]), 1e-6) << "iteration " << k;
    clamped = clamped || (poses[k].narrow(-1, 7, 2) == 0).any().item<bool>();
  }
  EXPECT_TRUE(clamped) << "the test setup should drive some FoV outputs to relu's zero";
  EXPECT_GT(max_abs_diff(poses[3], feedback[3]), 1e-3) << "feeding activated poses back must differ";
  EXPECT_GT(max_abs_diff(poses[3], summed[3]), 1e-3) << "summing activated poses must differ";
}

TEST(CameraHead, FirstIterationStartsFromEmptyPoseTokens) {
  at::manual_seed(3);
  CameraHead head(tiny_camera());
  randomise(*head, 0.5);
  const auto tokens = at::randn({1, 3, 2, 8});
  at::NoGradGuard guard;
  const auto before = head->forward(tokens, 1)[0];
  head->empty_pose_tokens.add_(at::randn({1, 1, 9}));
  const auto after = head->forward(tokens, 1)[0];
  EXPECT_GT(max_abs_diff(before, after), 1e-4);
  EXPECT_LT(max_abs_diff(after, reference_camera(*head, tokens, 1, PoseVariant::kOfficial)[0]), 1e-6);
  // Only the camera token (index 0 of P') is read.
  auto other = tokens.clone();
  other.narrow(2, 1, 1).normal_();
  EXPECT_TRUE(at::equal(head->forward(other, 1)[0], after));
}

// Gradients reach every parameter (the in-place ops are autograd-safe), and the iterations are
// detached as in VGGT's trunk_fn: p1 = detach(p0) + δ1(detach(p0)), so iteration 1's output sends no
// gradient to empty_pose_tokens (iteration 0's does).
TEST(CameraHead, BackwardReachesEveryParameterAndDetachesTheIterationsAsVggt) {
  at::manual_seed(7);
  CameraHead head(tiny_camera());
  randomise(*head, 0.5);
  for (size_t i = 0; i < head->trunk->size(); ++i) {
    head->trunk->ptr<BlockImpl>(i)->attn->set_kernel(AttentionKernel::kMaterialized);
  }
  const auto tokens = at::randn({1, 3, 2, 8});
  auto poses = head->forward(tokens, 2);
  (poses[0].sum() + poses[1].pow(2).sum()).backward();
  for (const auto& p : head->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_GT(p.value().grad().abs().sum().item<double>(), 0.0) << p.key();
  }
  // VGGT's trunk_fn detaches the running pose sum as well as the next iteration's input ("to avoid
  // backprop through time"): iteration 1's output reaches only its own delta, which sees iteration 0
  // through the detached input alone, so nothing of it flows back to the empty pose token, while
  // iteration 0's output does.
  auto linear_part_grad = [&](int iteration) {
    head->zero_grad();
    head->forward(tokens, 2)[iteration].narrow(-1, 0, 7).sum().backward();
    const auto g = head->empty_pose_tokens.grad();
    return g.defined() ? g.clone() : at::zeros_like(head->empty_pose_tokens);
  };
  const auto g0 = linear_part_grad(0), g1 = linear_part_grad(1);
  EXPECT_GT(g0.abs().max().item<double>(), 1e-3);
  EXPECT_EQ(g1.abs().max().item<double>(), 0.0) << g1;
}

// ---------------------------------------------------------------------------------------------
// DPT head: pieces with hand-computed values

TEST(DptHead, ActivationsKnownValues) {
  const auto x = at::tensor({-1.0, 0.0, 2.0}, at::kDouble);
  const double e = std::exp(1.0);
  EXPECT_TRUE(at::allclose(apply_head_activation(x, HeadActivation::kExp),
                           at::tensor({1 / e, 1.0, e * e}, at::kDouble)));
  EXPECT_TRUE(at::allclose(apply_head_activation(x, HeadActivation::kInvLog),
                           at::tensor({-(e - 1), 0.0, e * e - 1}, at::kDouble)));
  EXPECT_TRUE(at::allclose(apply_head_activation(x, HeadActivation::kExpPlusOne),
                           at::tensor({1 + 1 / e, 2.0, 1 + e * e}, at::kDouble)));
  EXPECT_TRUE(at::equal(apply_head_activation(x, HeadActivation::kLinear), x));
}

// 2×3 grid, image 42×28 (aspect 1.5), 8 channels: K = 2, ω = (1, 0.1).
// u = ±sx·2/3 = ±0.5547001962, 0; v = ±sy/2 = ±0.2773500981 (sx = 1.5/√3.25, sy = 1/√3.25).
TEST(DptHead, UvEmbeddingKnownValues) {
  const auto [u, v] = uv_grid(2, 3, 1.5, at::TensorOptions().dtype(at::kDouble));
  EXPECT_TRUE(at::allclose(u, at::tensor({-0.5547001962252291, 0.0, 0.5547001962252291}, at::kDouble)));
  EXPECT_TRUE(at::allclose(v, at::tensor({-0.2773500981126146, 0.2773500981126146}, at::kDouble)));

  const auto emb = uv_position_embedding(2, 3, 8, 1.5);
  ASSERT_EQ(emb.sizes(), (std::vector<int64_t>{2, 3, 8}));
  EXPECT_EQ(emb.scalar_type(), at::kFloat);
  // [sin(u), sin(0.1u), cos(u), cos(0.1u)] then the same for v.
  const double u_part[3][4] = {{-0.526688473, -0.055441578, 0.850058382, 0.998461933},
                               {0.0, 0.0, 1.0, 1.0},
                               {0.526688473, 0.055441578, 0.850058382, 0.998461933}};
  const double v_part[2][4] = {{-0.273807979, -0.027731454, 0.961784379, 0.999615409},
                               {0.273807979, 0.027731454, 0.961784379, 0.999615409}};
  for (int i = 0; i < 2; ++i) {
    for (int j = 0; j < 3; ++j) {
      for (int k = 0; k < 4; ++k) {
        EXPECT_NEAR(emb[i][j][k].item<double>(), u_part[j][k], 1e-7) << i << "," << j << "," << k;
        EXPECT_NEAR(emb[i][j][4 + k].item<double>(), v_part[i][k], 1e-7) << i << "," << j << "," << 4 + k;
      }
    }
  }

  // Applied to a feature map: + 0.1·embedding, channels first; the input is left alone.
  const auto zeros = at::zeros({2, 8, 2, 3});
  const auto added = add_uv_position_embedding(zeros, 42, 28);
  EXPECT_TRUE(at::equal(zeros, at::zeros_like(zeros)));
  EXPECT_TRUE(at::equal(added[1], (emb * 0.1).permute({2, 0, 1})));
  auto in_place = zeros.clone();
  add_uv_position_embedding_(in_place, 42, 28);
  EXPECT_TRUE(at::equal(in_place, added));
  // A float64 map stays float64 (promotion with the float32 table).
  EXPECT_EQ(add_uv_position_embedding(zeros.to(at::kDouble), 42, 28).scalar_type(), at::kDouble);
}

// One channel, 3×3 "identity" kernels with hand-set scale and bias:
// conv1(y) = y − 1, conv2(y) = 2y + 0.5. For x = [[−1, 2], [3, −4]]: relu(x) = [[0, 2], [3, 0]],
// relu(conv1(relu x)) = [[0, 1], [2, 0]], conv2 = [[0.5, 2.5], [4.5, 0.5]];
// + relu(x) (VGGT's in-place ReLU) = [[0.5, 4.5], [7.5, 0.5]]; the textbook + x would give
// [[−0.5, 4.5], [7.5, −3.5]].
TEST(DptHead, ResidualConvUnitInPlaceReluQuirk) {
  ResidualConvUnit rcu(1);
  auto centre = [](double value) {
    auto w = at::zeros({1, 1, 3, 3});
    w[0][0][1][1] = value;
    return w;
  };
  set_(rcu->conv1->weight, centre(1.0));
  set_(rcu->conv1->bias, at::full({1}, -1.0));
  set_(rcu->conv2->weight, centre(2.0));
  set_(rcu->conv2->bias, at::full({1}, 0.5));
  const auto x = at::tensor({-1.0f, 2.0f, 3.0f, -4.0f}).view({1, 1, 2, 2});
  const auto y = rcu->forward(x);
  EXPECT_TRUE(at::equal(y, at::tensor({0.5f, 4.5f, 7.5f, 0.5f}).view({1, 1, 2, 2}))) << y;
  EXPECT_TRUE(at::equal(x, at::tensor({-1.0f, 2.0f, 3.0f, -4.0f}).view({1, 1, 2, 2}))) << "input modified";
}

// Zero RCU convs make each RCU relu(x); an identity out_conv leaves the bilinear resize, which must
// use align_corners=True: for [[0, 1], [2, 3]] the ×2 output is j/3 + 2i/3 (align_corners=False
// would give 0.25 at (0, 1)).
TEST(DptHead, FusionBlockResizesWithAlignCorners) {
  FeatureFusionBlock top(1, /*has_residual=*/false), mid(1, /*has_residual=*/true);
  for (auto* block : {&top, &mid}) {
    for (auto& p : (*block)->parameters()) set_(p, at::zeros_like(p));
    set_((*block)->out_conv->weight, at::ones({1, 1, 1, 1}));
  }
  const auto x = at::tensor({0.0f, 1.0f, 2.0f, 3.0f}).view({1, 1, 2, 2});
  const auto doubled = top->forward(x);
  ASSERT_EQ(doubled.sizes(), (std::vector<int64_t>{1, 1, 4, 4}));
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) EXPECT_NEAR(doubled[0][0][i][j].item<double>(), j / 3.0 + 2.0 * i / 3.0, 1e-6);
  }
  const auto sized = top->forward(x, {}, {3, 5});  // x: j·(1/4), y: i·(1/2) -> j/4 + i
  ASSERT_EQ(sized.sizes(), (std::vector<int64_t>{1, 1, 3, 5}));
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 5; ++j) EXPECT_NEAR(sized[0][0][i][j].item<double>(), j / 4.0 + i, 1e-6);
  }
  // With a skip: x + relu(skip) = [[0, 2], [3, 3]], resized to 3×3 (centre = mean = 2).
  const auto skip = at::tensor({-1.0f, 1.0f, 1.0f, -1.0f}).view({1, 1, 2, 2});
  const auto merged = mid->forward(x, skip, {3, 3});
  EXPECT_TRUE(at::allclose(merged.view({9}), at::tensor({0.0f, 1.0f, 2.0f, 1.5f, 2.0f, 2.5f, 3.0f, 3.0f, 3.0f})))
      << merged;
  EXPECT_THROW(mid->forward(x), c10::Error);
  EXPECT_THROW(top->forward(x, skip), c10::Error);
}

// ---------------------------------------------------------------------------------------------
// DPT head: whole-head behaviour on small channels

DptHeadOptions tiny_dpt(int64_t output_dim, HeadActivation activation) {
  DptHeadOptions o;
  o.dim_in = 16;
  o.features = 16;
  o.out_channels = {8, 8, 12, 16};
  o.intermediate_layer_idx = {0, 2, 3, 5};  // not consecutive: entries 1 and 4 stay undefined
  o.output_dim = output_dim;
  o.activation = activation;
  return o;
}

std::vector<at::Tensor> tiny_tokens(int64_t b, int64_t s, int64_t hp, int64_t wp) {
  std::vector<at::Tensor> layers(6);
  for (int i : {0, 2, 3, 5}) layers[i] = at::randn({b, s, 5 + hp * wp, 16});
  return layers;
}

TEST(DptHead, OutputShapesNonSquare) {
  at::manual_seed(4);
  DptHead depth(tiny_dpt(2, HeadActivation::kExp));
  DptHead points(tiny_dpt(4, HeadActivation::kInvLog));
  struct Case {
    int64_t b, s, h, w;
  };
  at::NoGradGuard guard;
  for (const auto& c : {Case{1, 2, 126, 224}, Case{2, 1, 42, 70}, Case{1, 1, 294, 518}}) {
    const auto tokens = tiny_tokens(c.b, c.s, c.h / 14, c.w / 14);
    const auto [d, dc] = depth->forward(tokens, c.h, c.w, 5);
    EXPECT_EQ(d.sizes(), (std::vector<int64_t>{c.b, c.s, c.h, c.w, 1}));
    EXPECT_EQ(dc.sizes(), (std::vector<int64_t>{c.b, c.s, c.h, c.w}));
    EXPECT_TRUE(d.is_contiguous() && dc.is_contiguous());
    EXPECT_GT(d.min().item<double>(), 0.0);   // exp
    EXPECT_GT(dc.min().item<double>(), 1.0);  // 1 + exp
    const auto [p, pc] = points->forward(tokens, c.h, c.w, 5);
    EXPECT_EQ(p.sizes(), (std::vector<int64_t>{c.b, c.s, c.h, c.w, 3}));
    EXPECT_EQ(pc.sizes(), (std::vector<int64_t>{c.b, c.s, c.h, c.w}));
    EXPECT_TRUE(at::isfinite(p).all().item<bool>());
  }
}

TEST(DptHead, FrameChunkingDoesNotChangeNumbers) {
  at::manual_seed(5);
  DptHead head(tiny_dpt(4, HeadActivation::kInvLog));
  const auto tokens = tiny_tokens(2, 5, 3, 4);
  at::NoGradGuard guard;
  head->set_frames_chunk_size(8);
  const auto [v8, c8] = head->forward(tokens, 42, 56, 5);
  for (int64_t chunk : {1, 2, 0}) {
    head->set_frames_chunk_size(chunk);
    const auto [v, c] = head->forward(tokens, 42, 56, 5);
    EXPECT_TRUE(at::equal(v, v8)) << "chunk " << chunk << ": max |diff| " << max_abs_diff(v, v8);
    EXPECT_TRUE(at::equal(c, c8)) << "chunk " << chunk << ": max |diff| " << max_abs_diff(c, c8);
  }
  // Frame f of the result depends on frame f of the tokens only.
  auto changed = tokens;
  for (int i : {0, 2, 3, 5}) {
    changed[i] = tokens[i].clone();
    changed[i].narrow(1, 4, 1).normal_();
  }
  head->set_frames_chunk_size(2);
  const auto [vc, cc] = head->forward(changed, 42, 56, 5);
  EXPECT_TRUE(at::equal(vc.narrow(1, 0, 4), v8.narrow(1, 0, 4)));
  EXPECT_FALSE(at::equal(vc.narrow(1, 4, 1), v8.narrow(1, 4, 1)));
}

TEST(DptHead, ReadsOnlyItsLayersAndPatchTokens) {
  at::manual_seed(6);
  DptHead head(tiny_dpt(2, HeadActivation::kExp));
  auto tokens = tiny_tokens(1, 2, 2, 3);
  at::NoGradGuard guard;
  const auto [ref, ref_conf] = head->forward(tokens, 28, 42, 5);
  auto other = tokens;
  other[1] = at::randn({1, 2, 11, 16});                  // not an intermediate layer
  other[3] = tokens[3].clone();
  other[3].narrow(2, 0, 5).normal_();                    // special tokens only
  EXPECT_TRUE(at::equal(head->forward(other, 28, 42, 5).first, ref));
  other[3].narrow(2, 7, 1).normal_();                    // one patch token
  EXPECT_FALSE(at::equal(head->forward(other, 28, 42, 5).first, ref));
}

TEST(DptHead, BackwardReachesEveryParameter) {
  at::manual_seed(8);
  DptHead head(tiny_dpt(4, HeadActivation::kInvLog));
  auto tokens = tiny_tokens(1, 3, 2, 3);
  head->set_frames_chunk_size(2);
  const auto [values, conf] = head->forward(tokens, 28, 42, 5);
  (values.pow(2).mean() + conf.mean()).backward();
  for (const auto& p : head->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_GT(p.value().grad().abs().sum().item<double>(), 0.0) << p.key();
  }
}

TEST(DptHead, WinogradConvolutionsMatchTheDirectPathAndItsGradients) {
  // 64 features: the residual units and output_conv1 take the Winograd path, output_conv2's
  // 3×3 (32 -> 32) stays direct.
  auto options = tiny_dpt(4, HeadActivation::kInvLog);
  options.features = 64;
  options.out_channels = {16, 32, 64, 64};
  at::manual_seed(9);
  options.winograd = false;
  DptHead direct(options);
  options.winograd = true;
  DptHead winograd(options);
  {
    torch::NoGradGuard no_grad;
    const auto source = direct->named_parameters();
    for (auto& p : winograd->named_parameters()) p.value().copy_(source[p.key()]);
  }
  const auto tokens = tiny_tokens(1, 2, 3, 5);

  std::map<std::string, PartStats> ops;
  std::vector<std::pair<at::Tensor, at::Tensor>> outputs;
  for (DptHead* head : {&direct, &winograd}) {
    PartProfiler profiler(/*count_flops=*/true);
    outputs.push_back((*head)->forward(tokens, 42, 70, 5));
    const auto& [values, conf] = outputs.back();
    (values.pow(2).mean() + conf.mean()).backward();
    if (head == &winograd) ops = profiler.ops();
  }
  int64_t winograd_calls = 0;
  for (const auto& [name, stats] : ops)
    if (name.find("trig::winograd_conv3x3") != std::string::npos) winograd_calls += stats.calls;
  // layer3_rn, layer4_rn (64 -> 64; layer1/2_rn have 16 and 32 inputs), the 7 residual units' 14
  // convolutions and output_conv1 (64 -> 32).
  EXPECT_EQ(winograd_calls, 2 + 14 + 1);
  const double values_diff = max_abs_diff(outputs[1].first, outputs[0].first);
  EXPECT_LT(values_diff, 1e-4 * outputs[0].first.abs().max().item<double>()) << values_diff;
  EXPECT_LT(max_abs_diff(outputs[1].second, outputs[0].second), 1e-4 * outputs[0].second.abs().max().item<double>());
  const auto direct_parameters = direct->named_parameters();
  for (const auto& p : winograd->named_parameters()) {
    const auto& expected = direct_parameters[p.key()].grad();
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_LT(max_abs_diff(p.value().grad(), expected), 1e-3 * expected.abs().max().item<double>() + 1e-7) << p.key();
  }
}

// The Winograd kernel computes stride 1, zero padding 1, dilation 1, one group: any other 3×3 module
// must take its own forward even with winograd on (values, not only shapes).
TEST(DptHead, Conv3x3TakesTheWinogradPathOnlyForThePlainConvolution) {
  torch::manual_seed(3);
  const auto x = at::randn({1, 64, 13, 17});
  using torch::nn::Conv2dOptions;
  std::vector<std::pair<std::string, Conv2dOptions>> cases = {
      {"stride 2", Conv2dOptions(64, 32, 3).stride(2).padding(1)},
      {"dilation 2", Conv2dOptions(64, 32, 3).dilation(2).padding(2)},
      {"padding 0", Conv2dOptions(64, 32, 3).padding(0)},
      {"groups 2", Conv2dOptions(64, 32, 3).padding(1).groups(2)},
      {"reflect padding", Conv2dOptions(64, 32, 3).padding(1).padding_mode(torch::kReflect)},
  };
  for (auto& [name, options] : cases) {
    torch::nn::Conv2d conv(options);
    EXPECT_FALSE(is_plain_3x3(conv)) << name;
    const auto direct = conv->forward(x);
    const auto y = conv3x3(conv, x, /*winograd=*/true);
    ASSERT_EQ(y.sizes(), direct.sizes()) << name;
    EXPECT_TRUE(at::equal(y, direct)) << name;
  }
  torch::nn::Conv2d plain(Conv2dOptions(64, 32, 3).padding(1));
  EXPECT_TRUE(is_plain_3x3(plain));
  EXPECT_TRUE(at::allclose(conv3x3(plain, x, true), plain->forward(x), 1e-4, 1e-4));
}

TEST(DptHead, RejectsBadInput) {
  DptHead head(tiny_dpt(2, HeadActivation::kExp));
  auto tokens = tiny_tokens(1, 1, 2, 3);
  EXPECT_THROW(head->forward(tokens, 28, 56, 5), c10::Error);  // 2×4 patches, tokens hold 2×3
  auto missing = tokens;
  missing[5] = at::Tensor();
  EXPECT_THROW(head->forward(missing, 28, 42, 5), c10::Error);
  missing.resize(4);
  EXPECT_THROW(head->forward(missing, 28, 42, 5), c10::Error);
  DptHeadOptions bad = tiny_dpt(2, HeadActivation::kExp);
  bad.out_channels = {8, 8, 12};
  EXPECT_THROW(DptHead{bad}, c10::Error);
}

}  // namespace
}  // namespace trig::model
