// YAML configs: trig::Config::load (every tool's --config, `_base_` inheritance included) and the
// options the tools read from it (model, train, data, val_data, eval), each with read_options' strict
// checks. The input is a file in a private copy of the checkout's configs/, once in train/ and once
// in model/, so that `_base_` references to the real configs resolve as they do for those files.
// Config::to_yaml() is what trig_train saves into every checkpoint; reading it back must give the
// same text again.
#include "fuzz/fuzz_support.h"
#include "trig/core/config.h"
#include "trig/data/pipeline.h"
#include "trig/eval/protocol.h"
#include "trig/model/trig_model.h"
#include "trig/train/trainer.h"

namespace {

void read_sections(const trig::Config& config) {
  using namespace trig;
  fuzz::run([&] { read_options<model::ModelOptions>(config, "model"); });
  fuzz::run([&] { read_options<train::TrainOptions>(config, "train"); });
  fuzz::run([&] { read_options<data::DataOptions>(config, "data"); });
  if (config.has("val_data")) fuzz::run([&] { read_options<data::DataOptions>(config, "val_data"); });
  fuzz::run([&] { read_options<eval::EvalOptions>(config, "eval"); });
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  static fuzz::Layout configs(fuzz::source_dir() / "configs");
  for (const char* relative : {"train/fuzz_input.yaml", "model/fuzz_input.yaml"}) {
    configs.with_file(relative, fuzz::as_view(data, size), [&] {
      fuzz::run([&] {
        const Config config = Config::load((configs / relative).string());
        read_sections(config);
        const std::string text = config.to_yaml();
        std::string again;
        try {
          again = Config::from_string(text, "<to_yaml>").to_yaml();
        } catch (const Error& e) {
          fuzz::invariant_failed("Config::from_string(config.to_yaml()) parses", e.what() + std::string("\n") + text);
        }
        TRIG_FUZZ_ASSERT(again == text, "to_yaml() does not read back to itself:\n", text, "\n-- read back as --\n", again);
      });
    });
  }
  return 0;
}
