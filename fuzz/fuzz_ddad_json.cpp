// DDAD (DGP) JSON through the "ddad" reader (data::open_scenes): the scene-dataset JSON, the scene
// JSON (samples, datums, poses, protobuf-JSON timestamps) and the calibration JSON. The input takes
// the place of each of the three files of fuzz/layouts/ddad_json (one scene, two samples of CAMERA_01
// and LIDAR, every named file present) in turn.
#include "fuzz/fuzz_support.h"
#include "trig/data/scene.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  static fuzz::Layout root(fuzz::layout_source("ddad_json"));
  static const char* const kFiles[] = {"ddad.json", "scene_000/scene_0000.json", "scene_000/calibration/c0.json"};
  data::ReaderOptions options;
  options.type = "ddad";
  options.root = root.dir().string();
  options.extra = {{"cameras", "CAMERA_01"}, {"frame_step", "1"}};
  for (const char* file : kFiles) {
    root.with_file(file, fuzz::as_view(data, size), [&] {
      fuzz::run([&] {
        for (const auto& scene : data::open_scenes(options)) {
          const auto& info = scene->info();
          TRIG_FUZZ_ASSERT(info.cameras.size() == 1 && !info.frames.empty(), info.scene, ": ", info.cameras.size(),
                           " cameras, ", info.frames.size(), " frames");
        }
      });
    });
  }
  return 0;
}
