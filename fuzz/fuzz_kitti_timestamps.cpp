// KITTI timestamps.txt ("YYYY-MM-DD HH:MM:SS.nnnnnnnnn" per line): data::read_kitti_timestamps.
#include "fuzz/fuzz_support.h"
#include "trig/data/datasets/kitti.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  const auto path = fuzz::write_input("timestamps.txt", fuzz::as_view(data, size));
  fuzz::run([&] { data::read_kitti_timestamps(path); });
  return 0;
}
