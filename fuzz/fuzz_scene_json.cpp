// scene.json of a prepared scene: data::PreparedScene::open (read_scene_json, then the check that
// every file it names exists), as trig_infer --scene and the "prepared" reader open a scene folder.
// The input is scene.json in a copy of fuzz/layouts/scene_json, whose image and depth files exist.
#include "fuzz/fuzz_support.h"
#include "trig/data/prepared.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  static fuzz::Layout scene(fuzz::layout_source("scene_json"));
  scene.with_file("scene.json", fuzz::as_view(data, size), [&] {
    fuzz::run([&] {
      const auto opened = data::PreparedScene::open(scene.dir());
      const auto& info = opened->info();
      for (const auto& frame : info.frames) {
        TRIG_FUZZ_ASSERT(frame.images.size() == info.cameras.size() &&
                             (frame.depth.empty() || frame.depth.size() == info.cameras.size()),
                         frame.images.size(), " images and ", frame.depth.size(), " depth maps for ", info.cameras.size(),
                         " cameras");
      }
    });
  });
  return 0;
}
