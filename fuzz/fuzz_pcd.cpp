// PCD point clouds (OpenScene's MergedPointCloud, ASCII or binary data): data::read_pcd and the
// x, y, z columns the reader's depth() projects (PointCloud::xyz).
#include <ATen/ATen.h>

#include "fuzz/fuzz_support.h"
#include "trig/data/datasets/openscene.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  const auto path = fuzz::write_input("cloud.pcd", fuzz::as_view(data, size));
  fuzz::run([&] {
    const data::PointCloud cloud = data::read_pcd(path);
    TRIG_FUZZ_ASSERT(cloud.data.dim() == 2 && cloud.data.size(1) == static_cast<int64_t>(cloud.fields.size()),
                     "data ", cloud.data.sizes(), " for ", cloud.fields.size(), " fields");
    const at::Tensor xyz = cloud.xyz(path.string());
    TRIG_FUZZ_ASSERT(xyz.dim() == 2 && xyz.size(0) == cloud.data.size(0) && xyz.size(1) == 3, "xyz ", xyz.sizes());
  });
  return 0;
}
