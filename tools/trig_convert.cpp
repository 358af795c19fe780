// trig_convert: import public checkpoints into a TRIG model, or list a config's state-dict keys.
//
//   trig_convert --from vggt --input model.safetensors --config configs/model/trig_large.yaml --output trig.safetensors
//   trig_convert --from dinov2 --input dinov2_vitl14_reg4_pretrain.pth --config configs/model/trig_large.yaml --output init.safetensors
//   trig_convert --list-keys --config configs/model/vggt_1b.yaml
//   trig_convert --init --seed 0 --config configs/model/tiny.yaml --output tiny_init.safetensors

#include <ATen/ATen.h>

#include <iostream>

#include "tools/common/cli.h"
#include "trig/core/log.h"
#include "trig/core/config.h"
#include "trig/model/trig_model.h"
#include "trig/model/weights.h"

int main(int argc, char** argv) {
  CLI::App app{"Convert VGGT / DINOv2 / OmniVGGT checkpoints into TRIG weights, or list a model's keys", "trig_convert"};
  trig::tools::CommonArgs common;
  trig::tools::add_common_options(app, common);
  std::string from, input, config_path, output;
  std::vector<std::string> overrides;
  bool list_keys = false, init = false;
  uint64_t seed = 0;
  app.add_option("--config", config_path, "Model config (YAML with a model: section)")->required();
  app.add_option("--set", overrides, "Override a config key: --set model.depth=12 (repeatable)");
  app.add_flag("--list-keys", list_keys, "Print every state-dict key and shape (key<TAB>AxBxC) and exit");
  app.add_flag("--init", init, "Write the model's freshly initialised weights (seeded by --seed) instead of converting");
  app.add_option("--seed", seed, "Seed for --init");
  app.add_option("--from", from, "Checkpoint kind: vggt, dinov2 or omnivggt")->check(CLI::IsMember({"vggt", "dinov2", "omnivggt"}));
  app.add_option("--input", input, "Checkpoint to import (.safetensors, .pt or .pth)");
  app.add_option("--output", output, "Where to write the TRIG weights (.safetensors)");
  return trig::tools::run_tool(app, common, argc, argv, [&](c10::Device) {
    const auto config = trig::Config::load(config_path, overrides);
    const auto options = trig::read_options<trig::model::ModelOptions>(config, "model");
    at::manual_seed(seed);
    trig::model::TrigModel model(options);
    if (list_keys) {
      std::cout << "key\tshape\n";
      for (const auto& [key, tensor] : trig::model::state_dict(*model)) {
        std::string shape;
        for (int64_t d : tensor.sizes()) shape += (shape.empty() ? "" : "x") + std::to_string(d);
        std::cout << key << "\t" << shape << "\n";
      }
      return 0;
    }
    if (init) {
      if (output.empty()) throw trig::Error("", "trig_convert", "--init needs --output");
      trig::model::save_weights(output, *model, {{"format", "trig"}, {"model", options.name}, {"init_seed", std::to_string(seed)}});
      spdlog::info("wrote the initial weights of {} to {}", options.name, output);
      return 0;
    }
    if (from.empty() || input.empty() || output.empty()) {
      throw trig::Error("", "trig_convert", "--from, --input and --output are required unless --list-keys is given");
    }
    spdlog::info("reading {}", input);
    const auto source = trig::model::read_weights(input);
    const auto report = trig::model::import_checkpoint(*model, source, trig::model::parse_checkpoint_kind(from), input);
    spdlog::info("loaded {} tensors; {} kept at their initial values; {} checkpoint tensors ignored", report.loaded,
                 report.initialised.size(), report.ignored.size());
    for (const auto& k : report.initialised) spdlog::debug("initialised: {}", k);
    trig::model::save_weights(output, *model, {{"format", "trig"}, {"model", options.name}, {"converted_from", from}});
    spdlog::info("wrote {}", output);
    return 0;
  });
}
