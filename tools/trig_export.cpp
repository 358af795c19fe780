// trig_export: a model at a fixed clip size as a TorchScript file (trig/model/export.h) or an ONNX file
// (trig/model/onnx_export.h; docs/export.md), optionally checked: TorchScript against the native model,
// ONNX by ONNX's own checker and shape inference.
//
//   trig_export --config configs/model/tiny.yaml --checkpoint tiny.safetensors --frames 4 --cameras 6
//               --height 294 --width 518 --output tiny.pt --check   (one line)
//   trig_export ... --format onnx [--fp16] [--external-data auto|always|never] --output tiny.onnx --check

#include <torch/csrc/jit/serialization/import.h>

#include <filesystem>

#include "tools/common/cli.h"
#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/core/log.h"
#include "trig/model/export.h"
#include "trig/model/onnx_export.h"
#include "trig/model/weights.h"

int main(int argc, char** argv) {
  CLI::App app{"Export a TRIG model to TorchScript or ONNX", "trig_export"};
  trig::tools::CommonArgs common;
  trig::tools::add_common_options(app, common);
  std::string config_path, checkpoint, output;
  std::vector<std::string> overrides;
  trig::model::ExportSpec spec;
  bool check = false;
  std::string format = "torchscript";
  trig::model::OnnxExportOptions onnx;
  app.add_option("--config", config_path, "Model config (YAML with a model: section)")->required();
  app.add_option("--set", overrides, "Override a config key (repeatable)");
  bool random_weights = false;
  app.add_option("--checkpoint", checkpoint, "Model weights (.safetensors, .pt or .pth)");
  app.add_flag("--random-weights", random_weights, "No checkpoint: the model's random initialisation (benchmarks, tests)");
  int64_t seed = 0;
  app.add_option("--seed", seed, "--random-weights: the initialisation's seed (the same seed gives the same weights)");
  app.add_option("--frames", spec.frames, "T")->required();
  app.add_option("--cameras", spec.cameras, "C")->required();
  app.add_option("--height", spec.height, "Input height (multiple of 14)")->required();
  app.add_option("--width", spec.width, "Input width (multiple of 14)")->required();
  app.add_option("--output", output, "File to write (its folder must exist)")->required();
  app.add_option("--format", format, "torchscript (default) or onnx (opset 17, docs/export.md)")
      ->check(CLI::IsMember({"torchscript", "onnx"}));
  app.add_flag("--fp16", onnx.fp16, "ONNX: float16 weights and activations (LayerNorm, softmax, head activations in float32)");
  app.add_option("--external-data", onnx.external_data,
                 "ONNX: weights in <output>.data: auto (when over the 2 GiB protobuf limit), always or never")
      ->check(CLI::IsMember({"auto", "always", "never"}));
  app.add_option("--attention-chunk", onnx.attention_chunk,
                 "ONNX: attention in query chunks of this many rows (memory linear in the tokens): -1 = auto (where a "
                 "layer's scores would exceed 256 MiB), 0 = the plain MatMul-Softmax-MatMul");
  app.add_flag("--with-prior", spec.with_prior, "Export the metric variant that takes cam_from_ref and intrinsics");
  app.add_flag("--check", check,
               "TorchScript: reload and compare with the native model (max relative difference <= 1e-5); ONNX: ONNX's "
               "checker and strict shape inference");
  return trig::tools::run_tool(app, common, argc, argv, [&](c10::Device) {
    TRIG_CHECK(spec.frames > 0 && spec.cameras > 0, "", "--frames/--cameras", "must be positive");
    TRIG_CHECK(spec.height % 14 == 0 && spec.width % 14 == 0, "", "--height/--width", "must be multiples of 14, got ",
               spec.height, "x", spec.width);
    TRIG_CHECK(format == "onnx" || app.count("--attention-chunk") == 0, "", "--attention-chunk", "is an ONNX option (--format onnx)");
    TRIG_CHECK(format == "onnx" || (!onnx.fp16 && onnx.external_data == "auto"), "", "--fp16/--external-data",
               "apply to --format onnx only (TorchScript keeps the model's float32 parameters)");
    const auto folder = std::filesystem::path(output).has_parent_path() ? std::filesystem::path(output).parent_path()
                                                                        : std::filesystem::path(".");
    TRIG_CHECK(std::filesystem::is_directory(folder), output, "--output", "the folder ", folder.string(), " does not exist");
    const auto config = trig::Config::load(config_path, overrides);
    const auto options = trig::read_options<trig::model::ModelOptions>(config, "model");
    at::manual_seed(seed);  // --random-weights: reproducible files (a checkpoint overwrites them)
    trig::model::TrigModel model(options);
    TRIG_CHECK(!checkpoint.empty() != random_weights, "", "--checkpoint",
               "give either --checkpoint FILE or --random-weights (a model with untrained weights)");
    if (random_weights) {
      spdlog::warn("exporting the random initialisation (--random-weights): the file predicts nothing useful");
    } else {
      trig::model::load_state_dict(*model, trig::model::read_weights(checkpoint), checkpoint);
    }
    if (format == "onnx") {
      spdlog::info("exporting {} to ONNX at {} frames x {} cameras, {}x{}{}{}", options.name, spec.frames, spec.cameras,
                   spec.width, spec.height, spec.with_prior ? " with a pose prior" : "", onnx.fp16 ? ", float16" : "");
      const auto summary = trig::model::export_onnx(*model, spec, output, onnx);
      spdlog::info("wrote {} ({:.1f} MB){}", output, summary.file_bytes / 1e6,
                   summary.external ? " and its weights " + summary.data_file.string() : std::string());
      if (check) {
        trig::model::check_onnx(output);
        spdlog::info("check: ONNX checker and strict shape inference pass");
      }
      return 0;
    }
    spdlog::info("tracing {} at {} frames x {} cameras, {}x{}{}", options.name, spec.frames, spec.cameras, spec.width,
                 spec.height, spec.with_prior ? " with a pose prior" : "");
    auto traced = trig::model::export_torchscript(*model, spec);
    traced.save(output);
    spdlog::info("wrote {}", output);
    if (check) {
      auto loaded = torch::jit::load(output);
      const double diff = trig::model::max_relative_difference(*model, loaded, spec, trig::model::example_inputs(spec));
      spdlog::info("check: max relative difference between native and reloaded TorchScript = {:.3g}", diff);
      TRIG_CHECK(diff <= 1e-5, output, "", "exported module differs from the native model: max relative difference ",
                 diff, " > 1e-5");
    }
    return 0;
  });
}
