// KITTI calibration text (calib_cam_to_cam.txt, calib_velo_to_cam.txt, calib_imu_to_velo.txt):
// data::read_kitti_calibration, as the "kitti" reader reads a date folder. The input takes the
// place of each of the three files of fuzz/layouts/kitti_calib in turn.
#include "fuzz/fuzz_support.h"
#include "trig/data/datasets/kitti.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  static fuzz::Layout date(fuzz::layout_source("kitti_calib"));
  for (const char* file : {"calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"}) {
    date.with_file(file, fuzz::as_view(data, size), [&] {
      fuzz::run([&] {
        const auto calib = data::read_kitti_calibration(date.dir());
        for (size_t n = 0; n < 2; ++n) {
          TRIG_FUZZ_ASSERT(calib.width[n] >= 1 && calib.height[n] >= 1 && calib.K[n](0, 0) > 0 && calib.K[n](1, 1) > 0,
                           "camera ", n, ": ", calib.width[n], "x", calib.height[n], ", K\n", calib.K[n]);
        }
      });
    });
  }
  return 0;
}
