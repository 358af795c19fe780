// Scene-list files (a dataset's split, exclude lists): data::reader_support::read_scene_list, as every
// native reader reads `split` and extra `exclude`.
#include "fuzz/fuzz_support.h"
#include "trig/data/datasets/reader_support.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  const auto path = fuzz::write_input("split.txt", fuzz::as_view(data, size));
  fuzz::run([&] {
    const auto names = data::reader_support::read_scene_list(path);
    for (const auto& name : names) {
      TRIG_FUZZ_ASSERT(!name.empty() && name.find_first_of(" \t#") == std::string::npos, "scene name '", name, "'");
    }
  });
  return 0;
}
