// Raw LiDAR sweeps: nuScenes .pcd.bin (data::read_nuscenes_lidar, 5 float32 per point) and KITTI
// velodyne .bin (data::read_kitti_velodyne, 4 float32 per point), on the same bytes.
#include "fuzz/fuzz_support.h"
#include "trig/data/datasets/kitti.h"
#include "trig/data/datasets/nuscenes.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  const auto path = fuzz::write_input("sweep.bin", fuzz::as_view(data, size));
  fuzz::run([&] {
    const at::Tensor points = data::read_nuscenes_lidar(path);
    TRIG_FUZZ_ASSERT(points.dim() == 2 && points.size(1) == 5 && points.size(0) * 20 == static_cast<int64_t>(size), "points ",
                     points.sizes(), " from ", size, " bytes");
  });
  fuzz::run([&] {
    const at::Tensor points = data::read_kitti_velodyne(path);
    TRIG_FUZZ_ASSERT(points.dim() == 2 && points.size(1) == 4 && points.size(0) * 16 == static_cast<int64_t>(size), "points ",
                     points.sizes(), " from ", size, " bytes");
  });
  return 0;
}
