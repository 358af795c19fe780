// PLY point clouds (binary little-endian x y z + red green blue, as trig_infer writes them):
// io::read_ply.
#include <ATen/ATen.h>

#include "fuzz/fuzz_support.h"
#include "trig/io/geometry_files.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  const auto path = fuzz::write_input("points.ply", fuzz::as_view(data, size));
  fuzz::run([&] {
    const io::PointCloud cloud = io::read_ply(path);
    TRIG_FUZZ_ASSERT(cloud.points.dim() == 2 && cloud.points.size(1) == 3 && cloud.colors.sizes() == cloud.points.sizes(),
                     "points ", cloud.points.sizes(), ", colors ", cloud.colors.sizes());
  });
  return 0;
}
