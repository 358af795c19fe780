// The safe unpickler on its own: io::unpickle on the input bytes in memory, with the whitelist and
// limits of the OpenScene reader (data::numpy_unpickle_options: numpy arrays, _codecs.encode), then
// what the readers do with the values: data::to_numpy_array on the result and on its items, repr()
// (error messages) and depth(). (The checkpoint whitelist is fuzzed by fuzz_torch_checkpoint.)
#include "fuzz/fuzz_support.h"
#include "trig/data/datasets/openscene.h"
#include "trig/io/pickle.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  using Kind = io::PickleValue::Kind;
  static const io::UnpickleOptions options = data::numpy_unpickle_options();
  const std::string file = "input.pkl";
  fuzz::run([&] {
    const io::PickleValue value = io::unpickle(data, size, options, file);
    (void)value.repr();
    (void)value.depth();
    const auto as_array = [&](const io::PickleValue& v) { fuzz::run([&] { data::to_numpy_array(v, file, "value"); }); };
    as_array(value);
    if (value.is(Kind::List) || value.is(Kind::Tuple)) {
      for (const auto& item : value.as_sequence()) as_array(item);
    } else if (value.is(Kind::Dict)) {
      for (const auto& [key, item] : value.as_dict()) as_array(item);
    } else if (value.is(Kind::Object)) {
      for (const auto& arg : value.object_args()) as_array(arg);
    }
  });
  return 0;
}
