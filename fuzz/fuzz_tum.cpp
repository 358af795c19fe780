// TUM trajectories (timestamp tx ty tz qx qy qz qw per line): io::read_tum_trajectory.
#include "fuzz/fuzz_support.h"
#include "trig/io/geometry_files.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  const auto path = fuzz::write_input("trajectory.txt", fuzz::as_view(data, size));
  fuzz::run([&] { io::read_tum_trajectory(path); });
  return 0;
}
