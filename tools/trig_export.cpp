// trig_export: trace a model at a fixed clip size into a TorchScript file (inputs and outputs are
// documented in trig/model/export.h), optionally checking it against the native model.
//
//   trig_export --config configs/model/tiny.yaml --checkpoint tiny.safetensors --frames 4 --cameras 6 \
//               --height 294 --width 518 --output tiny.pt --check

#include <torch/csrc/jit/serialization/import.h>

#include "tools/common/cli.h"
#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/core/log.h"
#include "trig/model/export.h"
#include "trig/model/weights.h"

int main(int argc, char** argv) {
  CLI::App app{"Export a TRIG model to TorchScript", "trig_export"};
  trig::tools::CommonArgs common;
  trig::tools::add_common_options(app, common);
  std::string config_path, checkpoint, output;
  std::vector<std::string> overrides;
  trig::model::ExportSpec spec;
  bool check = false;
  app.add_option("--config", config_path, "Model config (YAML with a model: section)")->required();
  app.add_option("--set", overrides, "Override a config key (repeatable)");
  app.add_option("--checkpoint", checkpoint, "Model weights (.safetensors, .pt or .pth)")->required();
  app.add_option("--frames", spec.frames, "T")->required();
  app.add_option("--cameras", spec.cameras, "C")->required();
  app.add_option("--height", spec.height, "Input height (multiple of 14)")->required();
  app.add_option("--width", spec.width, "Input width (multiple of 14)")->required();
  app.add_option("--output", output, "TorchScript file to write")->required();
  app.add_flag("--with-prior", spec.with_prior, "Export the metric variant that takes cam_from_ref and intrinsics");
  app.add_flag("--check", check, "Reload the file and compare with the native model (max relative difference <= 1e-5)");
  return trig::tools::run_tool(app, common, argc, argv, [&](c10::Device) {
    TRIG_CHECK(spec.frames > 0 && spec.cameras > 0, "", "--frames/--cameras", "must be positive");
    TRIG_CHECK(spec.height % 14 == 0 && spec.width % 14 == 0, "", "--height/--width", "must be multiples of 14, got ",
               spec.height, "x", spec.width);
    const auto config = trig::Config::load(config_path, overrides);
    const auto options = trig::read_options<trig::model::ModelOptions>(config, "model");
    trig::model::TrigModel model(options);
    trig::model::load_state_dict(*model, trig::model::read_weights(checkpoint), checkpoint);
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
