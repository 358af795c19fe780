// rig.yaml of a user's own rig folder: data::open_rig_folder, as trig_infer --scene opens a folder
// without scene.json. The input is rig.yaml in a copy of fuzz/layouts/rig_yaml (two cameras with
// two small PNGs each), so that the images the file names exist.
#include "fuzz/fuzz_support.h"
#include "trig/data/rig_folder.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  static fuzz::Layout rig(fuzz::layout_source("rig_yaml"));
  rig.with_file("rig.yaml", fuzz::as_view(data, size), [&] {
    fuzz::run([&] {
      const auto folder = data::open_rig_folder(rig.dir());
      const auto& info = folder.scene->info();
      for (const auto& frame : info.frames) {
        TRIG_FUZZ_ASSERT(frame.images.size() == info.cameras.size(), frame.images.size(), " images for ",
                         info.cameras.size(), " cameras");
      }
    });
  });
  return 0;
}
