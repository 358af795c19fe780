// The ONNX export judged by ONNX Runtime (tests/python/run_onnx.py in the project's .venv): golden
// parity for the vggt_small golden configuration, the native model's outputs for `tiny` (with and
// without the prior) and a trig_large-structured config, float16 within its bound, external data,
// ONNX's checker, and the errors of bad requests.

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <iostream>
#include <map>

#include "tests/support/shared_data.h"
#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/io/safetensors.h"
#include "trig/model/onnx_export.h"
#include "trig/model/weights.h"

namespace trig::model {
namespace {

ModelOptions preset(const std::string& name) {
  return read_options<ModelOptions>(Config::load((test::source_dir() / "configs/model" / (name + ".yaml")).string()), "model");
}

ModelOptions tiny() {
  auto o = preset("tiny");
  o.img_size = 56;
  return o;
}

// trig_large's structure (24 layers, Rig blocks at {0,4,11,17,23}, camera trunk of 4, DPT taps at
// {4,11,17,23}, decoupled prior) at tiny widths.
ModelOptions large_structured() {
  auto o = preset("trig_large");
  o.img_size = 56;
  o.embed_dim = 64;
  o.num_heads = 2;
  o.backbone.depth = 2;
  o.backbone.num_heads = 2;
  o.camera_head.num_heads = 2;
  o.dpt.features = 32;
  o.dpt.out_channels = {16, 32, 64, 64};
  return o;
}

void perturb_prior_adapters(TrigModelImpl& model) {
  at::NoGradGuard g;
  if (model.aggregator->camera_adapters)
    for (auto& p : model.aggregator->camera_adapters->parameters()) p.normal_(0, 0.05);
}

// Runs `model_path` in ONNX Runtime on `inputs`; nullopt (and a skip message) without onnxruntime.
std::optional<std::map<std::string, at::Tensor>> run_ort(const std::filesystem::path& model_path, const io::NamedTensors& inputs,
                                                         const std::filesystem::path& dir) {
  io::save_safetensors(dir / "ort_in.safetensors", inputs);
  const std::string cmd = std::string(TRIG_ONNX_PYTHON) + " " + (test::source_dir() / "tests/python/run_onnx.py").string() + " " +
                          model_path.string() + " " + (dir / "ort_in.safetensors").string() + " " +
                          (dir / "ort_out.safetensors").string() + " > " + (dir / "ort.log").string() + " 2>&1";
  const int rc = std::system(cmd.c_str());
  if (WIFEXITED(rc) && WEXITSTATUS(rc) == 77) return std::nullopt;
  EXPECT_EQ(rc, 0) << test::read_bytes(dir / "ort.log");
  if (rc != 0) return std::map<std::string, at::Tensor>{};
  std::map<std::string, at::Tensor> out;
  for (auto& [k, v] : io::SafetensorsFile::open(dir / "ort_out.safetensors").load_all()) out[k] = v.clone();
  return out;
}

// Without onnxruntime the ONNX checks skip, except where TRIG_REQUIRE_ONNXRUNTIME=1 (.ci/run sets it:
// CI's .venv has the runtime, so a missing one is a broken install, not a reason to pass).
bool onnxruntime_required() {
  const char* v = std::getenv("TRIG_REQUIRE_ONNXRUNTIME");
  return v != nullptr && std::string(v) == "1";
}
#define TRIG_RUN_ORT(var, path, inputs, dir)                                                                       \
  auto var##_opt = run_ort(path, inputs, dir);                                                                     \
  if (!var##_opt && onnxruntime_required()) FAIL() << "TRIG_REQUIRE_ONNXRUNTIME=1 but " TRIG_ONNX_PYTHON " has no onnxruntime"; \
  if (!var##_opt) GTEST_SKIP() << "needs onnxruntime in " TRIG_ONNX_PYTHON " (scripts/install_deps.sh)";          \
  auto& var = *var##_opt

double relative_error(const at::Tensor& a, const at::Tensor& b) {
  const auto bd = b.to(at::kDouble);
  return (a.to(at::kDouble) - bd).abs().max().item<double>() / std::max(bd.abs().max().item<double>(), 1e-12);
}

io::NamedTensors spec_inputs(const ExportSpec& spec) {
  const auto x = example_inputs(spec);
  io::NamedTensors in = {{"images", x[0]}};
  if (spec.with_prior) {
    in.emplace_back("cam_from_ref", x[1]);
    in.emplace_back("intrinsics", x[2]);
  }
  return in;
}

// The outputs the native model gives for the export's inputs, under the graph's names.
std::map<std::string, at::Tensor> native_outputs(TrigModelImpl& model, const ExportSpec& spec, const io::NamedTensors& in) {
  model.eval();
  at::NoGradGuard g;
  std::optional<PriorInputs> prior;
  if (spec.with_prior) prior = PriorInputs{*io::find_tensor(in, "cam_from_ref"), *io::find_tensor(in, "intrinsics")};
  const auto out = model.forward(*io::find_tensor(in, "images"), spec.frames, prior);
  std::map<std::string, at::Tensor> m = {{"pose_enc", out.pose_enc}, {"depth", out.depth}, {"depth_conf", out.depth_conf},
                                         {"world_points", out.world_points}, {"world_points_conf", out.world_points_conf}};
  if (spec.with_prior) m["scale"] = out.scale;
  return m;
}

// Every native output is in the file, with its shape, and nothing else is.
void expect_same_outputs(const std::map<std::string, at::Tensor>& ort, const std::map<std::string, at::Tensor>& native,
                         double tolerance, const std::string& label) {
  ASSERT_EQ(ort.size(), native.size()) << label << ": the file has " << ort.size() << " outputs";
  for (const auto& [name, t] : native) {
    ASSERT_TRUE(ort.count(name)) << label << ": output '" << name << "' is missing";
    ASSERT_EQ(ort.at(name).sizes(), t.sizes()) << label << ": " << name;
    const double err = relative_error(ort.at(name), t);
    std::cout << "[ info ] " << label << ": " << name << " max |onnx - native| / max |native| = " << err << "\n";
    EXPECT_LE(err, tolerance) << label << ": " << name;
  }
}

}  // namespace

TEST(OnnxExport, GoldenVggtSmallInOnnxRuntimeReproducesTheGoldenOutputs) {
  TRIG_REQUIRE_SHARED(golden_dir, "golden/vggt_small");
  TrigModel model(preset("vggt_small_golden"));
  const auto weights = (golden_dir / "weights.safetensors").string();
  load_state_dict(*model, read_weights(weights), weights);
  const auto images = io::SafetensorsFile::open(golden_dir / "inputs.safetensors").tensor("images").to(at::kFloat);
  const auto golden = io::SafetensorsFile::open(golden_dir / "outputs.safetensors");
  test::ScratchDir dir;
  const ExportSpec spec{images.size(1), 1, images.size(3), images.size(4), false};
  const auto summary = export_onnx(*model, spec, dir / "vggt_small.onnx");
  EXPECT_FALSE(summary.external);
  EXPECT_NO_THROW(check_onnx(dir / "vggt_small.onnx"));
  TRIG_RUN_ORT(ort, dir / "vggt_small.onnx", (io::NamedTensors{{"images", images}}), dir.path());
  // The native parity test's tolerance: 1e-4 × the golden tensor's standard deviation.
  for (const auto& name : {"pose_enc", "depth", "depth_conf", "world_points", "world_points_conf"}) {
    ASSERT_TRUE(ort.count(name)) << name;
    const auto g = golden.tensor(name).to(at::kDouble);
    ASSERT_EQ(ort.at(name).sizes(), g.sizes()) << name;
    const double err = (ort.at(name).to(at::kDouble) - g).abs().max().item<double>();
    std::cout << "[ info ] " << name << ": max |onnx - golden| = " << err << " (" << err / g.std().item<double>()
              << " x std)\n";
    EXPECT_LE(err, 1e-4 * g.std().item<double>()) << name << ": max |onnx - golden| = " << err;
  }
}

TEST(OnnxExport, TinyAndLargeStructuredMatchTheNativeModelInOnnxRuntime) {
  struct Case {
    std::string label;
    ModelOptions options;
    ExportSpec spec;
    int64_t attention_chunk = -1;
  };
  const std::vector<Case> cases = {{"tiny", tiny(), {2, 2, 28, 56, false}},
                                   {"tiny with prior", tiny(), {2, 3, 28, 56, true}},
                                   {"tiny with prior, attention in 7-row query chunks", tiny(), {2, 3, 28, 56, true}, 7},
                                   {"trig_large-structured with prior", large_structured(), {2, 2, 28, 42, true}}};
  for (const auto& c : cases) {
    TrigModel model(c.options);
    perturb_prior_adapters(*model);
    test::ScratchDir dir;
    OnnxExportOptions onnx;
    onnx.attention_chunk = c.attention_chunk;
    const auto summary = export_onnx(*model, c.spec, dir / "m.onnx", onnx);
    EXPECT_NO_THROW(check_onnx(dir / "m.onnx")) << c.label;
    // At these sizes the automatic choice is the plain form; 7 rows chunk every layer with more tokens
    // (an odd count that divides none of them: the last chunk is shorter).
    if (c.attention_chunk == 7) EXPECT_GT(summary.chunked_attention_layers, 0) << c.label;
    else EXPECT_EQ(summary.chunked_attention_layers, 0) << c.label;
    // The UV tables: one per shape, shared by the depth and point heads. tiny's levels are 16, 32, 64
    // and 64 channels at the patch grid (the last two one shape) plus the full-size one: 4, not 10.
    if (c.options.dpt.out_channels == std::vector<int64_t>{16, 32, 64, 64}) EXPECT_EQ(summary.uv_tables, 4) << c.label;
    const auto in = spec_inputs(c.spec);
    TRIG_RUN_ORT(ort, dir / "m.onnx", in, dir.path());
    // Measured: at most 1.0e-6 of each output's largest value (float rounding); a wrong op is O(1e-2).
    expect_same_outputs(ort, native_outputs(*model, c.spec, in), 1e-5, c.label);
    // Other images than the example's give the native answers too (nothing input-dependent was folded).
    auto other = in;
    other[0].second = at::rand_like(in[0].second);
    TRIG_RUN_ORT(ort2, dir / "m.onnx", other, dir.path());
    expect_same_outputs(ort2, native_outputs(*model, c.spec, other), 1e-5, c.label + ", other images");
  }
}

TEST(OnnxExport, Float16StaysWithinItsBound) {
  at::manual_seed(0);
  TrigModel model(tiny());
  perturb_prior_adapters(*model);
  const ExportSpec spec{2, 2, 28, 56, true};
  test::ScratchDir dir;
  OnnxExportOptions fp16;
  fp16.fp16 = true;
  const auto half = export_onnx(*model, spec, dir / "half.onnx", fp16);
  const auto full = export_onnx(*model, spec, dir / "full.onnx");
  // Weights in half the bytes (LayerNorm parameters and small tables stay float32).
  EXPECT_LT(half.weight_bytes, 0.6 * full.weight_bytes);
  EXPECT_NO_THROW(check_onnx(dir / "half.onnx"));
  const auto in = spec_inputs(spec);
  TRIG_RUN_ORT(ort, dir / "half.onnx", in, dir.path());
  const auto native = native_outputs(*model, spec, in);
  // float16 keeps 11 significant bits (relative rounding 4.9e-4); through the backbone, 4 aggregator
  // layers and the heads it grows to about 1e-3 of an output's largest value (measured, seed 0:
  // pose_enc 1.1e-3, world_points 6.5e-4, depth 7.8e-5; other seeds up to 1.3e-3); the bound leaves ~4x.
  for (const auto& [name, t] : native) {
    ASSERT_TRUE(ort.count(name)) << name;
    EXPECT_EQ(ort.at(name).scalar_type(), at::kFloat) << name << ": outputs are float32 in both precisions";
    const double err = relative_error(ort.at(name), t);
    std::cout << "[ info ] float16: " << name << " max |onnx - native| / max |native| = " << err << "\n";
    EXPECT_LE(err, 5e-3) << name;
  }
}

TEST(OnnxExport, ExternalDataRoundTripAndTheProtobufLimit) {
  EXPECT_FALSE(onnx_needs_external_data(int64_t{100} << 20));
  EXPECT_TRUE(onnx_needs_external_data(kOnnxProtobufLimit));
  EXPECT_TRUE(onnx_needs_external_data(int64_t{4} << 30));  // TRIG-L in float32
  TrigModel model(tiny());
  const ExportSpec spec{2, 2, 28, 56, false};
  test::ScratchDir dir;
  OnnxExportOptions always;
  always.external_data = "always";
  const auto ext = export_onnx(*model, spec, dir / "ext.onnx", always);
  ASSERT_TRUE(ext.external);
  ASSERT_TRUE(std::filesystem::exists(dir / "ext.onnx.data"));
  EXPECT_GT(static_cast<int64_t>(std::filesystem::file_size(dir / "ext.onnx.data")), ext.weight_bytes / 2);
  EXPECT_LT(ext.file_bytes, ext.weight_bytes / 4);  // the weights are not in the model file
  EXPECT_NO_THROW(check_onnx(dir / "ext.onnx"));
  export_onnx(*model, spec, dir / "inline.onnx");
  EXPECT_FALSE(std::filesystem::exists(dir / "inline.onnx.data"));
  const auto in = spec_inputs(spec);
  TRIG_RUN_ORT(a, dir / "ext.onnx", in, dir.path());
  TRIG_RUN_ORT(b, dir / "inline.onnx", in, dir.path());
  for (const auto& [name, t] : b) EXPECT_TRUE(at::equal(a.at(name), t)) << name;
  // A missing data file is the checker's error, naming the model.
  std::filesystem::remove(dir / "ext.onnx.data");
  try {
    check_onnx(dir / "ext.onnx");
    ADD_FAILURE() << "a model without its external data passed the check";
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), (dir / "ext.onnx").string());
  }
}

TEST(OnnxExport, CheckRejectsTruncatedAndCorruptedFiles) {
  TrigModel model(tiny());
  test::ScratchDir dir;
  export_onnx(*model, {1, 2, 28, 56, false}, dir / "m.onnx");
  const auto bytes = test::read_bytes(dir / "m.onnx");
  const auto write = [&](const std::string& name, const std::string& content) {
    std::ofstream(dir / name, std::ios::binary) << content;
    return dir / name;
  };
  for (const auto& [label, path] : {std::make_pair("truncated", write("truncated.onnx", bytes.substr(0, bytes.size() / 2))),
                                    std::make_pair("empty", write("empty.onnx", "")),
                                    std::make_pair("text", write("text.onnx", "not an onnx model\n"))}) {
    try {
      check_onnx(path);
      ADD_FAILURE() << label << " file passed the check";
    } catch (const Error& e) {
      EXPECT_EQ(e.file(), path.string()) << label;
    }
  }
  try {
    check_onnx(dir / "missing.onnx");
    ADD_FAILURE() << "a missing file passed the check";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no such file"), std::string::npos) << e.what();
  }
}

TEST(OnnxExport, BadRequestsAreClearErrors) {
  TrigModel model(tiny());
  test::ScratchDir dir;
  const auto expect_error = [&](const std::function<void()>& f, const std::string& needle) {
    try {
      f();
      ADD_FAILURE() << "no error; expected one mentioning '" << needle << "'";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expect_error([&] { export_onnx(*model, {1, 2, 30, 56, false}, dir / "m.onnx"); }, "multiples of the patch size");
  expect_error([&] { export_onnx(*model, {1, 2, 28, 56, false}, dir / "no_such_folder" / "m.onnx"); }, "does not exist");
  OnnxExportOptions bad_chunk;
  bad_chunk.attention_chunk = -2;
  expect_error([&] { export_onnx(*model, {1, 2, 28, 56, false}, dir / "m.onnx", bad_chunk); }, "--attention-chunk");
  expect_error([&] { export_onnx(*model, {0, 2, 28, 56, false}, dir / "m.onnx"); }, "must be positive");
  OnnxExportOptions sometimes;
  sometimes.external_data = "sometimes";
  expect_error([&] { export_onnx(*model, {1, 2, 28, 56, false}, dir / "m.onnx", sometimes); }, "auto, always or never");
  auto causal = tiny();
  causal.causal.enabled = true;
  causal.prior.scale = "rig";
  TrigModel causal_model(causal);
  expect_error([&] { export_onnx(*causal_model, {2, 2, 28, 56, false}, dir / "m.onnx"); }, "model.causal");
  auto vggt = preset("vggt_small_golden");
  TrigModel no_prior(vggt);
  expect_error([&] { export_onnx(*no_prior, {1, 2, 28, 56, true}, dir / "m.onnx"); }, "has no prior");
  EXPECT_FALSE(std::filesystem::exists(dir / "m.onnx"));
}

#ifdef TRIG_TOOLS_DIR
// The command line: an ONNX export that passes its own check, and one clear line for each bad request.
TEST(OnnxExportTool, WritesACheckedFileAndRejectsBadRequests) {
  test::ScratchDir dir;
  const auto run = [&](const std::string& args) {
    const std::string cmd = std::string(TRIG_TOOLS_DIR) + "/trig_export --config " +
                            (test::source_dir() / "configs/model/tiny.yaml").string() + " --set model.img_size=56 " + args +
                            " > " + (dir / "log.txt").string() + " 2>&1";
    const int rc = std::system(cmd.c_str());
    return std::make_pair(rc, test::read_bytes(dir / "log.txt"));
  };
  const std::string size = " --frames 1 --cameras 2 --height 28 --width 56";
  const auto ok = run("--random-weights" + size + " --format onnx --output " + (dir / "m.onnx").string() + " --check");
  EXPECT_EQ(ok.first, 0) << ok.second;
  EXPECT_TRUE(std::filesystem::exists(dir / "m.onnx")) << ok.second;
  EXPECT_NE(ok.second.find("ONNX checker and strict shape inference pass"), std::string::npos) << ok.second;
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"--random-weights" + size + " --fp16 --output " + (dir / "t.pt").string(), "--fp16"},
      {"--random-weights --frames 1 --cameras 2 --height 30 --width 56 --format onnx --output " + (dir / "b.onnx").string(),
       "multiples of 14"},
      {"--random-weights" + size + " --format onnx --output " + (dir / "missing" / "b.onnx").string(), "does not exist"},
      {size + " --format onnx --output " + (dir / "b.onnx").string(), "--random-weights"},
      {"--random-weights" + size + " --format tflite --output " + (dir / "b.onnx").string(), "--format"},
  };
  for (const auto& [args, needle] : bad) {
    const auto [rc, log] = run(args);
    EXPECT_NE(rc, 0) << args;
    EXPECT_NE(log.find(needle), std::string::npos) << args << "\n" << log;
    EXPECT_EQ(log.find("terminate called"), std::string::npos) << log;
  }
}
#endif

}  // namespace trig::model
