// Waymo v1 segments: TFRecord framing, the Frame protobuf and the zlib range images, through the
// "waymo" reader (data::open_scenes on one .tfrecord, cameras FRONT and FRONT_LEFT, every record,
// every laser), with every view then read (image decoding + undistortion, LiDAR points + projection).
//
// Both CRCs of every record are recomputed first (else a mutated record would only ever reach the
// CRC check); the framing of the bytes as given is scanned too. The records are also decoded from a
// heap copy of exactly their size (the reader itself works on a memory map, where AddressSanitizer
// does not see overreads).
#include <string>

#include "fuzz/fuzz_support.h"
#include "trig/data/datasets/waymo.h"

namespace {

namespace waymo = trig::data::waymo;

void store_le32(std::string& s, uint64_t at, uint32_t v) {
  for (int i = 0; i < 4; ++i) s[at + i] = static_cast<char>(v >> (8 * i) & 0xff);
}

// Record: uint64 length, masked CRC-32C of the length, data, masked CRC-32C of the data.
void fix_tfrecord_crcs(std::string& s) {
  uint64_t pos = 0;
  while (s.size() - pos >= 16) {
    uint64_t length = 0;
    for (int i = 7; i >= 0; --i) length = length << 8 | static_cast<uint8_t>(s[pos + i]);
    store_le32(s, pos + 8, waymo::masked_crc32c(s.data() + pos, 8));
    if (length > s.size() - pos - 16) break;
    store_le32(s, pos + 12 + length, waymo::masked_crc32c(s.data() + pos + 12, length));
    pos += 16 + length;
  }
}

void decode_in_memory(const trig::fuzz::ExactBuffer& buffer, const std::string& file) {
  using trig::fuzz::run;
  const auto records = waymo::scan_tfrecord(buffer.data(), buffer.size(), file);
  for (size_t i = 0; i < records.size(); ++i) {
    const std::string_view bytes(reinterpret_cast<const char*>(buffer.data() + records[i].offset), records[i].size);
    run([&] {
      const waymo::Frame frame = waymo::parse_frame(bytes, file, static_cast<int64_t>(i));
      for (const auto& laser : frame.lasers) {
        for (const auto* ri : {&laser.ri_return1, &laser.ri_return2}) {
          for (const std::string_view compressed : {ri->range_image_compressed, ri->range_image_pose_compressed}) {
            if (!compressed.empty()) run([&] { waymo::decode_matrix_float(compressed, file, "range image"); });
          }
        }
      }
    });
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  const std::string file = "segment.tfrecord";
  fuzz::run([&] { waymo::scan_tfrecord(data, size, file, /*check_data=*/true); });

  std::string fixed(fuzz::as_view(data, size));
  fix_tfrecord_crcs(fixed);
  const fuzz::ExactBuffer buffer(fixed);
  fuzz::run([&] { decode_in_memory(buffer, file); });

  data::ReaderOptions options;
  options.type = "waymo";
  options.root = fuzz::write_input(file, fixed).string();
  options.extra = {{"cameras", "FRONT,FRONT_LEFT"}, {"frame_step", "1"}, {"lasers", "all"}};
  fuzz::run([&] {
    for (const auto& scene : data::open_scenes(options)) {
      const auto& info = scene->info();
      for (size_t f = 0; f < info.frames.size(); ++f) {
        for (size_t c = 0; c < info.cameras.size(); ++c) {
          fuzz::run([&] { scene->image(f, c); });
          fuzz::run([&] { scene->depth(f, c); });
        }
      }
    }
  });
  return 0;
}
