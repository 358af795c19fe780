// OpenScene / NAVSIM log pickles through the "openscene" reader (data::open_scenes, as trig_prepare,
// trig_train and trig_eval open datasets): the per-frame dicts, their numpy arrays, the grouping into
// scenes and the undistortion set-up. The input is the one log of the run; check_files is off, since
// the images and point clouds it names are not here (their readers have their own targets).
#include "fuzz/fuzz_support.h"
#include "trig/data/scene.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  const auto log = fuzz::write_input("log.pkl", fuzz::as_view(data, size));
  data::ReaderOptions options;
  options.type = "openscene";
  options.root = fuzz::scratch_dir().string();
  options.extra = {{"logs", log.string()}, {"sensor_blobs", fuzz::scratch_dir().string()}, {"check_files", "false"}};
  fuzz::run([&] {
    for (const auto& scene : data::open_scenes(options)) {
      const auto& info = scene->info();
      TRIG_FUZZ_ASSERT(!info.frames.empty() && info.cameras.size() == 8, info.scene, ": ", info.frames.size(),
                       " frames, ", info.cameras.size(), " cameras");
      for (const auto& frame : info.frames) {
        TRIG_FUZZ_ASSERT(frame.images.size() == info.cameras.size(), info.scene, ": ", frame.images.size(), " images for ",
                         info.cameras.size(), " cameras");
      }
    }
  });
  return 0;
}
