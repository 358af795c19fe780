// Waymo range images on their own: waymo::decode_matrix_float (zlib inflate + the MatrixFloat
// protobuf) and waymo::range_image_to_points. The input is the MatrixFloat protobuf, compressed
// here so that mutated matrices reach the decoder and the geometry (inside a segment they sit behind
// zlib's Adler-32); the input as a zlib stream is decoded too. The points are computed with a laser
// calibration of beam_inclination_min/max, with one of per-row inclinations, and, for [H,W,6]
// matrices, with the matrix as its own per-pixel poses (TOP's range_image_pose_compressed).
#include <Eigen/Core>
#include <zlib.h>

#include <cmath>
#include <string>

#include "fuzz/fuzz_support.h"
#include "trig/data/datasets/waymo.h"

namespace {

namespace waymo = trig::data::waymo;

std::string zlib_compress(std::string_view raw) {
  uLongf n = compressBound(static_cast<uLong>(raw.size()));
  std::string out(n, '\0');
  const int rc = compress2(reinterpret_cast<Bytef*>(out.data()), &n, reinterpret_cast<const Bytef*>(raw.data()),
                           static_cast<uLong>(raw.size()), 1);
  TRIG_FUZZ_ASSERT(rc == Z_OK, "compress2 failed: ", rc);
  out.resize(n);
  return out;
}

waymo::LaserCalibration top_calibration() {
  waymo::LaserCalibration c;
  c.name = waymo::kTop;
  c.beam_inclination_min = -0.3;
  c.beam_inclination_max = 0.05;
  c.extrinsic = {1, 0, 0, 1.4, 0, 1, 0, 0, 0, 0, 1, 2.2, 0, 0, 0, 1};
  return c;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  const std::string file = "segment.tfrecord", where = "record 0: Frame.lasers(TOP).ri_return1.range_image_compressed";
  const std::string_view input = fuzz::as_view(data, size);
  fuzz::run([&] { waymo::decode_matrix_float(input, file, where); });
  fuzz::run([&] {
    const waymo::MatrixFloat m = waymo::decode_matrix_float(zlib_compress(input), file, where);
    const waymo::LaserCalibration by_range = top_calibration();
    fuzz::run([&] { waymo::range_image_to_points(m, by_range, nullptr, nullptr, file, where); });
    if (m.shape[0] <= 256) {
      waymo::LaserCalibration by_row = by_range;
      for (int64_t r = 0; r < m.shape[0]; ++r) by_row.beam_inclinations.push_back(-0.3 + 0.35 * r / m.shape[0]);
      fuzz::run([&] { waymo::range_image_to_points(m, by_row, nullptr, nullptr, file, where); });
    }
    if (m.shape[2] == 6) {
      Eigen::Matrix4d world_from_vehicle = Eigen::Matrix4d::Identity();
      world_from_vehicle(0, 3) = 100;
      fuzz::run([&] { waymo::range_image_to_points(m, by_range, &m, &world_from_vehicle, file, where); });
    }
  });
  return 0;
}
