// trainer_state.json of a training checkpoint: train::read_checkpoint, as trig_train --resume reads a
// checkpoint folder. The input is trainer_state.json in a copy of fuzz/layouts/trainer_state_json
// (step_00000007/ with valid model, optimizer and rng safetensors and config.yaml).
#include "fuzz/fuzz_support.h"
#include "trig/train/checkpoint.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  static fuzz::Layout checkpoints(fuzz::layout_source("trainer_state_json"));
  checkpoints.with_file("step_00000007/trainer_state.json", fuzz::as_view(data, size), [&] {
    fuzz::run([&] {
      const auto c = train::read_checkpoint(checkpoints / "step_00000007");
      TRIG_FUZZ_ASSERT(c.state.step == 7 && !c.optimizer.empty() && c.rng.defined(), "step ", c.state.step, ", ",
                       c.optimizer.size(), " optimizer shards");
    });
    fuzz::run([&] { train::latest_checkpoint(checkpoints.dir()); });
  });
  return 0;
}
