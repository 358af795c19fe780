// KITTI OXTS records (oxts/data/<frame>.txt): data::read_oxts_packet, then the poses the "kitti"
// reader derives from them (data::oxts_poses: Mercator scale of the first record, relative poses).
#include "fuzz/fuzz_support.h"
#include "trig/data/datasets/kitti.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  const auto path = fuzz::write_input("0000000000.txt", fuzz::as_view(data, size));
  fuzz::run([&] {
    const data::OxtsPacket packet = data::read_oxts_packet(path);
    data::OxtsPacket later = packet;
    later.values[0] += 1e-4;  // a second record ~10 m away
    later.values[5] += 0.1;
    const auto poses = data::oxts_poses({packet, later});
    TRIG_FUZZ_ASSERT(poses.size() == 2, poses.size(), " poses for 2 records");
  });
  return 0;
}
