// COLMAP text models: io::read_colmap_text on a folder. The input takes the place of each of
// cameras.txt, images.txt and points3D.txt of fuzz/layouts/colmap in turn.
#include "fuzz/fuzz_support.h"
#include "trig/io/geometry_files.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  static fuzz::Layout model(fuzz::layout_source("colmap"));
  for (const char* file : {"cameras.txt", "images.txt", "points3D.txt"}) {
    model.with_file(file, fuzz::as_view(data, size), [&] {
      fuzz::run([&] {
        const io::ColmapModel m = io::read_colmap_text(model.dir());
        TRIG_FUZZ_ASSERT(m.points.dim() == 2 && m.points.size(1) == 3 && m.colors.sizes() == m.points.sizes(), "points ",
                         m.points.sizes(), ", colors ", m.colors.sizes());
      });
    });
  }
  return 0;
}
