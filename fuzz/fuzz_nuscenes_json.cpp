// nuScenes JSON tables through the "nuscenes" reader (data::open_scenes): streaming table parsing,
// token lookups across tables, the keyframe chains and the camera / LiDAR calibration. The input
// takes the place of each table of fuzz/layouts/nuscenes_json (one scene of two keyframes, six
// cameras and LIDAR_TOP, every named file present) in turn, so the other tables stay consistent.
#include "fuzz/fuzz_support.h"
#include "trig/data/scene.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  static fuzz::Layout root(fuzz::layout_source("nuscenes_json"));
  static const char* const kTables[] = {"sensor", "calibrated_sensor", "scene", "sample", "sample_data", "ego_pose", "log"};
  data::ReaderOptions options;
  options.type = "nuscenes";
  options.root = root.dir().string();
  for (const char* table : kTables) {
    root.with_file(std::string("v1.0-mini/") + table + ".json", fuzz::as_view(data, size), [&] {
      fuzz::run([&] {
        for (const auto& scene : data::open_scenes(options)) {
          const auto& info = scene->info();
          TRIG_FUZZ_ASSERT(info.cameras.size() == 6 && !info.frames.empty(), info.scene, ": ", info.cameras.size(),
                           " cameras, ", info.frames.size(), " frames");
        }
      });
    });
  }
  return 0;
}
