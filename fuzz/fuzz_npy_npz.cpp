// DDAD point clouds: ddad::parse_npy on the input bytes in memory, and ddad::read_npz_points (libzip,
// CRC check, then the .npy parser) twice: on the input as an archive (the CRCs of its stored members
// recomputed first) and on an archive built here with the input as its data.npy member.
#include "fuzz/fuzz_support.h"
#include "trig/data/datasets/ddad.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  namespace ddad = data::ddad;
  const std::string_view input = fuzz::as_view(data, size);
  fuzz::run([&] { ddad::parse_npy(input, "input.npy", "data.npy"); });
  std::string archive(input);
  fuzz::fix_zip_crcs(archive);
  fuzz::run([&] { ddad::read_npz_points(fuzz::write_input("input.npz", archive)); });
  fuzz::run([&] {
    const at::Tensor points = ddad::read_npz_points(fuzz::write_input("wrapped.npz", fuzz::stored_zip({{"data.npy", std::string(input)}})));
    TRIG_FUZZ_ASSERT(points.dim() == 2 && points.size(1) >= 3 && points.scalar_type() == at::kDouble, "points ",
                     points.sizes(), " ", points.scalar_type());
  });
  return 0;
}
