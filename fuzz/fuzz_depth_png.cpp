// 16-bit depth PNGs (prepared scenes, KITTI depth ground truth): io::read_depth_png, and
// io::read_image_rgb (every reader's image path) on the same file. The CRC of every PNG chunk is
// recomputed first, so that mutated headers and data reach the decoder and the checks behind it.
#include <ATen/ATen.h>

#include "fuzz/fuzz_support.h"
#include "trig/io/image.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  std::string png(fuzz::as_view(data, size));
  fuzz::fix_png_crcs(png);
  const auto path = fuzz::write_input("depth.png", png);
  fuzz::run([&] {
    const at::Tensor depth = io::read_depth_png(path);
    TRIG_FUZZ_ASSERT(depth.dim() == 2 && depth.scalar_type() == at::kFloat && depth.numel() > 0, "depth ", depth.sizes(),
                     " ", depth.scalar_type());
    TRIG_FUZZ_ASSERT(depth.min().item<float>() >= 0.f && depth.max().item<float>() <= 65535.f / 256.f,
                     "depth outside [0, 65535/256] m");
  });
  fuzz::run([&] {
    const at::Tensor image = io::read_image_rgb(path);
    TRIG_FUZZ_ASSERT(image.dim() == 3 && image.size(0) == 3 && image.scalar_type() == at::kFloat, "image ", image.sizes());
  });
  return 0;
}
