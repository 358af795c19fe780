#include "trig/data/datasets/waymo.h"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <zlib.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <sstream>

#include "trig/core/error.h"
#include "trig/data/datasets/ddad.h"
#include "trig/data/lidar.h"
#include "trig/geometry/transform.h"
#include "trig/io/file.h"
#include "trig/io/image.h"
#include "trig/io/image_decode.h"
#include "trig/io/resample.h"
#include "trig/data/datasets/reader_support.h"
#include "trig/data/datasets/text.h"

namespace fs = std::filesystem;

namespace trig::data::waymo {

// ---- CRC32C ----------------------------------------------------------------------------------------
namespace {

struct Crc32cTables {
  uint32_t t[8][256];
  Crc32cTables() {
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1u) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
      t[0][i] = c;
    }
    for (uint32_t i = 0; i < 256; ++i) {
      for (int s = 1; s < 8; ++s) t[s][i] = (t[s - 1][i] >> 8) ^ t[0][t[s - 1][i] & 0xffu];
    }
  }
};

const Crc32cTables& crc_tables() {
  static const Crc32cTables tables;
  return tables;
}

uint64_t load_le64(const uint8_t* p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
uint32_t load_le32(const uint8_t* p) {
  return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) | (static_cast<uint32_t>(p[2]) << 16) |
         (static_cast<uint32_t>(p[3]) << 24);
}
void store_le(std::string& out, uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) out += static_cast<char>((v >> (8 * i)) & 0xff);
}

std::string hex32(uint32_t v) {
  char buf[16];
  std::snprintf(buf, sizeof(buf), "0x%08X", v);
  return buf;
}

}  // namespace

uint32_t crc32c(const void* data, size_t size, uint32_t crc) {
  const auto& t = crc_tables().t;
  const auto* p = static_cast<const uint8_t*>(data);
  uint32_t c = ~crc;
  // Slicing-by-8: eight bytes per step through eight tables (bytes are combined little-endian).
  while (size >= 8) {
    const uint64_t w = load_le64(p) ^ c;
    c = t[7][w & 0xff] ^ t[6][(w >> 8) & 0xff] ^ t[5][(w >> 16) & 0xff] ^ t[4][(w >> 24) & 0xff] ^ t[3][(w >> 32) & 0xff] ^
        t[2][(w >> 40) & 0xff] ^ t[1][(w >> 48) & 0xff] ^ t[0][w >> 56];
    p += 8;
    size -= 8;
  }
  while (size-- > 0) c = t[0][(c ^ *p++) & 0xffu] ^ (c >> 8);
  return ~c;
}

uint32_t masked_crc32c(const void* data, size_t size) {
  const uint32_t c = crc32c(data, size);
  return ((c >> 15) | (c << 17)) + 0xA282EAD8u;
}

// ---- TFRecord --------------------------------------------------------------------------------------

std::vector<RecordSpan> scan_tfrecord(const uint8_t* data, size_t size, const std::string& file, bool check_data) {
  std::vector<RecordSpan> out;
  size_t pos = 0;
  while (pos < size) {
    const size_t index = out.size();
    const std::string field = "record " + std::to_string(index);
    const size_t left = size - pos;
    TRIG_CHECK(left >= 12, file, field, "truncated record header at byte ", pos, " (", left,
               " bytes left, 12 needed for the length and its CRC)");
    const uint64_t length = load_le64(data + pos);
    const uint32_t stored = load_le32(data + pos + 8), computed = masked_crc32c(data + pos, 8);
    TRIG_CHECK(stored == computed, file, field, "length CRC mismatch at byte ", pos, " (stored ", hex32(stored), ", computed ",
               hex32(computed), "): corrupt file or not a TFRecord");
    TRIG_CHECK(length <= left - 12 && left - 12 - length >= 4, file, field, "truncated record: ", length,
               " data bytes + 4 CRC bytes declared, ", left - 12, " left");
    RecordSpan span{pos + 12, length};
    if (check_data) check_record_crc(data, size, span, index, file);
    out.push_back(span);
    pos += 12 + length + 4;
  }
  return out;
}

void check_record_crc(const uint8_t* data, size_t size, const RecordSpan& r, size_t index, const std::string& file) {
  TORCH_CHECK(r.offset + r.size + 4 <= size, "check_record_crc: record outside the file");
  const uint32_t stored = load_le32(data + r.offset + r.size), computed = masked_crc32c(data + r.offset, r.size);
  TRIG_CHECK(stored == computed, file, "record " + std::to_string(index), "data CRC mismatch (stored ", hex32(stored),
             ", computed ", hex32(computed), "): the record is corrupt");
}

std::string tfrecord_record(std::string_view payload) {
  std::string out;
  store_le(out, payload.size(), 8);
  store_le(out, masked_crc32c(out.data(), 8), 4);
  out.append(payload.data(), payload.size());
  store_le(out, masked_crc32c(payload.data(), payload.size()), 4);
  return out;
}

// ---- protobuf wire format --------------------------------------------------------------------------
namespace {
const char* wire_name(int w) {
  switch (w) {
    case 0: return "0 (varint)";
    case 1: return "1 (64-bit)";
    case 2: return "2 (length-delimited)";
    case 3: return "3 (start group)";
    case 4: return "4 (end group)";
    case 5: return "5 (32-bit)";
    default: return "6/7 (invalid)";
  }
}
}  // namespace

WireReader::WireReader(std::string_view bytes, const std::string& file, std::string where)
    : begin_(reinterpret_cast<const uint8_t*>(bytes.data())),
      end_(begin_ + bytes.size()),
      pos_(begin_),
      file_(&file),
      where_(std::move(where)) {}

void WireReader::fail(const char* name, const std::string& why) const {
  throw Error(*file_, name && *name ? where_ + "." + name : where_, why);
}

uint64_t WireReader::read_varint(const char* what) {
  uint64_t v = 0;
  for (int i = 0; i < 10; ++i) {
    if (pos_ == end_) fail(nullptr, std::string("truncated varint (") + what + ") at byte " + std::to_string(pos_ - begin_));
    const uint8_t b = *pos_++;
    if (i == 9 && b > 1) fail(nullptr, std::string("bad varint (") + what + ", more than 64 bits) at byte " + std::to_string(pos_ - begin_ - 10));
    v |= static_cast<uint64_t>(b & 0x7f) << (7 * i);
    if ((b & 0x80) == 0) return v;
  }
  fail(nullptr, std::string("bad varint (") + what + ", more than 10 bytes) at byte " + std::to_string(pos_ - begin_ - 10));
}

bool WireReader::next() {
  if (pos_ == end_) return false;
  const size_t at = pos_ - begin_;
  const uint64_t tag = read_varint("field tag");
  const int w = static_cast<int>(tag & 7);
  const uint64_t number = tag >> 3;
  if (number == 0 || number > 0x1FFFFFFF) fail(nullptr, "invalid field number " + std::to_string(number) + " at byte " + std::to_string(at));
  number_ = static_cast<uint32_t>(number);
  const std::string f = "field " + std::to_string(number_);
  switch (w) {
    case 0:
      wire_ = WireType::kVarint;
      value_ = read_varint(f.c_str());
      break;
    case 1:
      wire_ = WireType::kFixed64;
      if (end_ - pos_ < 8) fail(nullptr, f + ": truncated 64-bit value at byte " + std::to_string(pos_ - begin_));
      value_ = load_le64(pos_);
      pos_ += 8;
      break;
    case 2: {
      wire_ = WireType::kBytes;
      const uint64_t len = read_varint(f.c_str());
      const auto left = static_cast<uint64_t>(end_ - pos_);
      if (len > left) {
        fail(nullptr, f + ": length " + std::to_string(len) + " runs past the end of the message (" + std::to_string(left) +
                          " bytes left at byte " + std::to_string(pos_ - begin_) + ")");
      }
      bytes_ = std::string_view(reinterpret_cast<const char*>(pos_), static_cast<size_t>(len));
      pos_ += len;
      break;
    }
    case 5:
      wire_ = WireType::kFixed32;
      if (end_ - pos_ < 4) fail(nullptr, f + ": truncated 32-bit value at byte " + std::to_string(pos_ - begin_));
      value_ = load_le32(pos_);
      pos_ += 4;
      break;
    default:
      fail(nullptr, f + ": unsupported wire type " + wire_name(w) + " at byte " + std::to_string(at));
  }
  return true;
}

void WireReader::expect(WireType type, const char* name) const {
  if (wire_ != type) {
    fail(name, std::string("expected wire type ") + wire_name(static_cast<int>(type)) + ", got " +
                   wire_name(static_cast<int>(wire_)));
  }
}

uint64_t WireReader::varint(const char* name) const {
  expect(WireType::kVarint, name);
  return value_;
}

double WireReader::fixed_double(const char* name) const {
  expect(WireType::kFixed64, name);
  double d;
  std::memcpy(&d, &value_, 8);
  return d;
}

float WireReader::fixed_float(const char* name) const {
  expect(WireType::kFixed32, name);
  const auto v = static_cast<uint32_t>(value_);
  float f;
  std::memcpy(&f, &v, 4);
  return f;
}

std::string_view WireReader::bytes(const char* name) const {
  expect(WireType::kBytes, name);
  return bytes_;
}

void WireReader::append_doubles(const char* name, std::vector<double>& out) const {
  if (wire_ == WireType::kFixed64) {
    out.push_back(fixed_double(name));
    return;
  }
  if (wire_ != WireType::kBytes) fail(name, std::string("expected repeated doubles (wire type 1 or 2), got ") + wire_name(static_cast<int>(wire_)));
  if (bytes_.size() % 8 != 0) fail(name, "packed doubles: length " + std::to_string(bytes_.size()) + " is not a multiple of 8");
  const size_t n = bytes_.size() / 8, at = out.size();
  if (n == 0) return;  // an empty packed field: memcpy must not see the null pointers of empty buffers
  out.resize(at + n);
  std::memcpy(out.data() + at, bytes_.data(), n * 8);
}

void WireReader::append_floats(const char* name, std::vector<float>& out) const {
  if (wire_ == WireType::kFixed32) {
    out.push_back(fixed_float(name));
    return;
  }
  if (wire_ != WireType::kBytes) fail(name, std::string("expected repeated floats (wire type 5 or 2), got ") + wire_name(static_cast<int>(wire_)));
  if (bytes_.size() % 4 != 0) fail(name, "packed floats: length " + std::to_string(bytes_.size()) + " is not a multiple of 4");
  const size_t n = bytes_.size() / 4, at = out.size();
  if (n == 0) return;  // as append_doubles
  out.resize(at + n);
  std::memcpy(out.data() + at, bytes_.data(), n * 4);
}

void WireReader::append_varints(const char* name, std::vector<int64_t>& out) const {
  if (wire_ == WireType::kVarint) {
    out.push_back(static_cast<int64_t>(value_));
    return;
  }
  if (wire_ != WireType::kBytes) fail(name, std::string("expected repeated integers (wire type 0 or 2), got ") + wire_name(static_cast<int>(wire_)));
  WireReader packed(bytes_, *file_, where_ + "." + name);
  while (packed.pos_ != packed.end_) out.push_back(static_cast<int64_t>(packed.read_varint("packed value")));
}

WireReader WireReader::message(const char* name, const std::string& suffix) const {
  expect(WireType::kBytes, name);
  return WireReader(bytes_, *file_, where_ + "." + name + suffix);
}

// ---- Frame -----------------------------------------------------------------------------------------
namespace {

const std::vector<std::string>& camera_names() {
  static const std::vector<std::string> n{"UNKNOWN", "FRONT", "FRONT_LEFT", "FRONT_RIGHT", "SIDE_LEFT", "SIDE_RIGHT"};
  return n;
}
const std::vector<std::string>& laser_names() {
  static const std::vector<std::string> n{"UNKNOWN", "TOP", "FRONT", "SIDE_LEFT", "SIDE_RIGHT", "REAR"};
  return n;
}

std::vector<double> parse_transform(WireReader r) {
  std::vector<double> m;
  while (r.next()) {
    if (r.number() == 1) r.append_doubles("transform", m);
  }
  if (!m.empty() && m.size() != 16) r.fail("transform", "expected 16 values (a 4x4 row-major matrix), got " + std::to_string(m.size()));
  for (const double v : m) {
    if (!std::isfinite(v)) r.fail("transform", "holds a non-finite value");
  }
  return m;
}

CameraCalibration parse_camera_calibration(WireReader r) {
  CameraCalibration c;
  while (r.next()) {
    switch (r.number()) {
      case 1: c.name = static_cast<int64_t>(r.varint("name")); break;
      case 2: r.append_doubles("intrinsic", c.intrinsic); break;
      case 3: c.extrinsic = parse_transform(r.message("extrinsic")); break;
      case 4: c.width = static_cast<int32_t>(r.varint("width")); break;
      case 5: c.height = static_cast<int32_t>(r.varint("height")); break;
      default: break;
    }
  }
  if (!c.intrinsic.empty() && c.intrinsic.size() != 9) {
    r.fail("intrinsic", "expected 9 values (f_u, f_v, c_u, c_v, k1, k2, p1, p2, k3), got " + std::to_string(c.intrinsic.size()));
  }
  return c;
}

LaserCalibration parse_laser_calibration(WireReader r) {
  LaserCalibration c;
  while (r.next()) {
    switch (r.number()) {
      case 1: c.name = static_cast<int64_t>(r.varint("name")); break;
      case 2: r.append_doubles("beam_inclinations", c.beam_inclinations); break;
      case 3: c.beam_inclination_min = r.fixed_double("beam_inclination_min"); break;
      case 4: c.beam_inclination_max = r.fixed_double("beam_inclination_max"); break;
      case 5: c.extrinsic = parse_transform(r.message("extrinsic")); break;
      default: break;
    }
  }
  return c;
}

void parse_context(WireReader r, Frame& f) {
  size_t cams = f.camera_calibrations.size(), lasers = f.laser_calibrations.size();
  while (r.next()) {
    switch (r.number()) {
      case 1: f.context_name = std::string(r.bytes("name")); break;
      case 2: f.camera_calibrations.push_back(parse_camera_calibration(r.message("camera_calibrations", "[" + std::to_string(cams++) + "]"))); break;
      case 3: f.laser_calibrations.push_back(parse_laser_calibration(r.message("laser_calibrations", "[" + std::to_string(lasers++) + "]"))); break;
      default: break;
    }
  }
}

CameraImage parse_camera_image(WireReader r) {
  CameraImage im;
  while (r.next()) {
    switch (r.number()) {
      case 1: im.name = static_cast<int64_t>(r.varint("name")); break;
      case 2: im.image = r.bytes("image"); break;
      case 3: im.pose = parse_transform(r.message("pose")); break;
      case 5: im.pose_timestamp = r.fixed_double("pose_timestamp"); break;
      default: break;
    }
  }
  return im;
}

RangeImage parse_range_image(WireReader r) {
  RangeImage ri;
  while (r.next()) {
    switch (r.number()) {
      case 1: r.fail("range_image", "the deprecated uncompressed range_image (field 1) is not supported; expected range_image_compressed");
      case 2: ri.range_image_compressed = r.bytes("range_image_compressed"); break;
      case 4: ri.range_image_pose_compressed = r.bytes("range_image_pose_compressed"); break;
      default: break;
    }
  }
  return ri;
}

Laser parse_laser(WireReader r) {
  Laser l;
  while (r.next()) {
    switch (r.number()) {
      case 1: l.name = static_cast<int64_t>(r.varint("name")); break;
      case 2: l.ri_return1 = parse_range_image(r.message("ri_return1")); break;
      case 3: l.ri_return2 = parse_range_image(r.message("ri_return2")); break;
      default: break;
    }
  }
  return l;
}

// zlib stream → bytes (bounded, so a corrupt length cannot exhaust memory).
std::string inflate_zlib(std::string_view in, const std::string& file, const std::string& where) {
  constexpr size_t kMax = size_t(1) << 30;
  TRIG_CHECK(in.size() < (size_t(1) << 32), file, where, "compressed data too large");
  TRIG_CHECK(!in.empty(), file, where, "empty zlib stream");
  z_stream s{};
  TRIG_CHECK(inflateInit(&s) == Z_OK, file, where, "zlib: cannot initialise inflate");
  struct End {
    z_stream* s;
    ~End() { inflateEnd(s); }
  } end{&s};
  s.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
  s.avail_in = static_cast<uInt>(in.size());
  std::string out(std::min(std::max<size_t>(in.size() * 4, 4096), kMax), '\0');  // never above the cap
  while (true) {
    if (s.total_out == out.size()) {
      TRIG_CHECK(out.size() < kMax, file, where, "zlib: inflated data exceed ", kMax, " bytes");
      out.resize(std::min(out.size() * 2, kMax));
    }
    s.next_out = reinterpret_cast<Bytef*>(out.data() + s.total_out);
    s.avail_out = static_cast<uInt>(std::min<size_t>(out.size() - s.total_out, std::numeric_limits<uInt>::max()));
    const int ret = inflate(&s, Z_NO_FLUSH);
    if (ret == Z_STREAM_END) break;
    if (ret == Z_OK) continue;
    if (ret == Z_BUF_ERROR && s.avail_in == 0) TRIG_FAIL(file, where, "zlib: truncated stream (", in.size(), " bytes)");
    if (ret == Z_BUF_ERROR) continue;
    TRIG_FAIL(file, where, "zlib: ", s.msg != nullptr ? s.msg : "corrupt stream", " (not a valid zlib stream)");
  }
  TRIG_CHECK(s.avail_in == 0, file, where, "zlib: ", s.avail_in, " trailing bytes after the compressed stream");
  out.resize(s.total_out);
  return out;
}

}  // namespace

std::string camera_name(int64_t id) {
  return id > 0 && id < static_cast<int64_t>(camera_names().size()) ? camera_names()[id] : "UNKNOWN(" + std::to_string(id) + ")";
}
std::string laser_name(int64_t id) {
  return id > 0 && id < static_cast<int64_t>(laser_names().size()) ? laser_names()[id] : "UNKNOWN(" + std::to_string(id) + ")";
}

Frame parse_frame(std::string_view bytes, const std::string& file, int64_t record) {
  Frame f;
  WireReader r(bytes, file, "record " + std::to_string(record) + ": Frame");
  size_t images = 0, lasers = 0;
  while (r.next()) {
    switch (r.number()) {
      case 1: parse_context(r.message("context"), f); break;
      case 2: f.timestamp_micros = static_cast<int64_t>(r.varint("timestamp_micros")); break;
      case 3: f.pose = parse_transform(r.message("pose")); break;
      case 4: f.images.push_back(parse_camera_image(r.message("images", "[" + std::to_string(images++) + "]"))); break;
      case 5: f.lasers.push_back(parse_laser(r.message("lasers", "[" + std::to_string(lasers++) + "]"))); break;
      default: break;
    }
  }
  return f;
}

MatrixFloat decode_matrix_float(std::string_view compressed, const std::string& file, const std::string& where) {
  const std::string raw = inflate_zlib(compressed, file, where);
  MatrixFloat m;
  WireReader r(raw, file, where + " (MatrixFloat)");
  while (r.next()) {
    if (r.number() == 1) {
      r.append_floats("data", m.data);
    } else if (r.number() == 2) {
      WireReader shape = r.message("shape");
      while (shape.next()) {
        if (shape.number() == 1) shape.append_varints("dims", m.shape);
      }
    }
  }
  TRIG_CHECK(m.shape.size() == 3, file, where, "expected a 3-D matrix [H, W, C], got ", m.shape.size(), " dims");
  size_t count = 1;
  for (auto& d : m.shape) {
    d = static_cast<int32_t>(d);  // int32 on the wire
    TRIG_CHECK(d > 0 && d < (int64_t(1) << 20), file, where, "matrix dimension ", d, " out of range");
    count *= static_cast<size_t>(d);
  }
  TRIG_CHECK(count == m.data.size(), file, where, "shape [", m.shape[0], ", ", m.shape[1], ", ", m.shape[2], "] needs ", count,
             " values, the matrix holds ", m.data.size());
  return m;
}

Eigen::Matrix4d to_matrix(const std::vector<double>& v) {
  TORCH_CHECK(v.size() == 16, "waymo::to_matrix: expected 16 values, got ", v.size());
  Eigen::Matrix4d m;
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) m(i, j) = v[i * 4 + j];
  }
  return m;
}

at::Tensor range_image_to_points(const MatrixFloat& ri, const LaserCalibration& calib, const MatrixFloat* pixel_pose,
                                 const Eigen::Matrix4d* world_from_vehicle, const std::string& file, const std::string& where) {
  TRIG_CHECK(ri.shape.size() == 3 && ri.shape[2] >= 1, file, where, "range image must be [H, W, C>=1]");
  const int64_t H = ri.shape[0], W = ri.shape[1], C = ri.shape[2];
  const std::string lname = laser_name(calib.name);
  TRIG_CHECK(calib.extrinsic.size() == 16, file, where, "laser ", lname, " has no extrinsic in its calibration");
  const Eigen::Matrix4d E = to_matrix(calib.extrinsic);
  TRIG_CHECK(geometry::is_rigid(E), file, where, "the extrinsic of laser ", lname, " is not a rigid transform");
  std::vector<double> incl(H);
  if (!calib.beam_inclinations.empty()) {
    TRIG_CHECK(static_cast<int64_t>(calib.beam_inclinations.size()) == H, file, where, "laser ", lname, " has ",
               calib.beam_inclinations.size(), " beam inclinations for a range image of ", H, " rows");
    incl = calib.beam_inclinations;
  } else {
    TRIG_CHECK(calib.beam_inclination_max > calib.beam_inclination_min, file, where, "laser ", lname,
               " has neither beam_inclinations nor beam_inclination_min < beam_inclination_max");
    for (int64_t r = 0; r < H; ++r) {
      incl[r] = calib.beam_inclination_min + (r + 0.5) / H * (calib.beam_inclination_max - calib.beam_inclination_min);
    }
  }
  std::reverse(incl.begin(), incl.end());  // row 0 = the highest beam
  std::vector<double> cos_incl(H), sin_incl(H), cos_az(W), sin_az(W);
  for (int64_t r = 0; r < H; ++r) {
    cos_incl[r] = std::cos(incl[r]);
    sin_incl[r] = std::sin(incl[r]);
  }
  const double az_correction = std::atan2(E(1, 0), E(0, 0));
  for (int64_t c = 0; c < W; ++c) {
    const double az = ((W - c - 0.5) / W * 2.0 - 1.0) * M_PI - az_correction;
    cos_az[c] = std::cos(az);
    sin_az[c] = std::sin(az);
  }
  Eigen::Matrix4d vehicle_from_world = Eigen::Matrix4d::Identity();
  if (pixel_pose != nullptr) {
    TRIG_CHECK(pixel_pose->shape.size() == 3 && pixel_pose->shape[0] == H && pixel_pose->shape[1] == W && pixel_pose->shape[2] == 6,
               file, where, "range_image_pose_compressed must be [", H, ", ", W, ", 6] like the range image");
    TRIG_CHECK(world_from_vehicle != nullptr, file, where, "per-pixel poses need the frame pose");
    vehicle_from_world = geometry::invert_rigid(*world_from_vehicle);
  }
  const Eigen::Matrix3d R = E.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = E.topRightCorner<3, 1>();
  std::vector<double> out;
  out.reserve(static_cast<size_t>(H * W) * 3);
  for (int64_t r = 0; r < H; ++r) {
    for (int64_t c = 0; c < W; ++c) {
      const double range = ri.data[static_cast<size_t>((r * W + c) * C)];
      if (!(range > 0)) continue;  // no return (also NaN)
      Eigen::Vector3d p = R * Eigen::Vector3d(range * cos_incl[r] * cos_az[c], range * cos_incl[r] * sin_az[c], range * sin_incl[r]) + t;
      if (pixel_pose != nullptr) {
        const float* pp = pixel_pose->data.data() + (r * W + c) * 6;
        const double cr = std::cos(pp[0]), sr = std::sin(pp[0]), cp = std::cos(pp[1]), sp = std::sin(pp[1]),
                     cy = std::cos(pp[2]), sy = std::sin(pp[2]);
        Eigen::Matrix3d Rp;  // Rz(yaw) · Ry(pitch) · Rx(roll)
        Rp << cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
            -sp, cp * sr, cp * cr;
        const Eigen::Vector3d world = Rp * p + Eigen::Vector3d(pp[3], pp[4], pp[5]);
        p = vehicle_from_world.topLeftCorner<3, 3>() * world + vehicle_from_world.topRightCorner<3, 1>();
      }
      out.push_back(p.x());
      out.push_back(p.y());
      out.push_back(p.z());
    }
  }
  const int64_t n = static_cast<int64_t>(out.size() / 3);
  return at::from_blob(out.data(), {n, 3}, at::kDouble).clone();
}

const Eigen::Matrix4d& waymo_cam_from_opencv() {
  static const Eigen::Matrix4d m = [] {
    Eigen::Matrix4d t = Eigen::Matrix4d::Zero();
    t(0, 2) = 1;   // waymo x (forward) = cv z
    t(1, 0) = -1;  // waymo y (left)    = −cv x
    t(2, 1) = -1;  // waymo z (up)      = −cv y
    t(3, 3) = 1;
    return t;
  }();
  return m;
}

Eigen::Matrix3d intrinsic_matrix(const CameraCalibration& c) {
  TORCH_CHECK(c.intrinsic.size() == 9, "waymo::intrinsic_matrix: expected 9 intrinsic values");
  Eigen::Matrix3d K;
  K << c.intrinsic[0], 0, c.intrinsic[2], 0, c.intrinsic[1], c.intrinsic[3], 0, 0, 1;
  return K;
}

std::vector<double> distortion_coeffs(const CameraCalibration& c) {
  TORCH_CHECK(c.intrinsic.size() == 9, "waymo::distortion_coeffs: expected 9 intrinsic values");
  return {c.intrinsic[4], c.intrinsic[5], c.intrinsic[6], c.intrinsic[7], c.intrinsic[8]};
}

// ---- the scene -------------------------------------------------------------------------------------
namespace {


struct FrameData {
  size_t record = 0;
  RecordSpan span;
  Eigen::Matrix4d world_from_vehicle = Eigen::Matrix4d::Identity();
  std::vector<std::string_view> jpeg;                   // per camera, into the mapping
  std::vector<Eigen::Matrix4d> world_from_vehicle_cam;  // per camera: CameraImage.pose
  std::vector<Laser> lasers;                            // the configured lasers that have range images
};

class WaymoScene final : public GridScene {
 public:
  WaymoScene(std::shared_ptr<io::MappedFile> file, SceneInfo info, std::vector<FrameData> frames,
             std::vector<std::vector<double>> distortion, std::map<int64_t, LaserCalibration> lasers, bool both_returns)
      : file_(std::move(file)),
        info_(std::move(info)),
        frames_(std::move(frames)),
        distortion_(std::move(distortion)),
        lasers_(std::move(lasers)),
        both_returns_(both_returns),
        crc_checked_(new std::atomic<bool>[frames_.size()]) {
    for (size_t i = 0; i < frames_.size(); ++i) crc_checked_[i] = false;
  }

  const SceneInfo& info() const override { return info_; }

  at::Tensor image(size_t frame, size_t camera) const override {
    // Widened plane by plane, BGR -> RGB.
    const at::Tensor bgr = undistorted_bgr(frame, camera);
    return bgr.permute({2, 0, 1}).flip({0}).to(at::kFloat).div_(255.f).contiguous();
  }

  // Undistortion needs the full-size pixels; the resize then runs on the bytes.
  at::Tensor image_on_grid(size_t frame, size_t camera, int64_t width, int64_t height, bool) const override {
    return io::resample_bicubic_aa(undistorted_bgr(frame, camera).contiguous(), height, width);
  }

  at::Tensor depth(size_t frame, size_t camera) const override {
    const auto& cam = info_.cameras.at(camera);
    return depth_on_grid(frame, camera, cam.width, cam.height);
  }

 private:
  // [H,W,3] uint8, BGR as decoded, undistorted.
  at::Tensor undistorted_bgr(size_t frame, size_t camera) const {
    check(frame, camera);
    verify(frame);
    const auto& cam = info_.cameras[camera];
    const std::string what = file_->path() + ": record " + std::to_string(frames_[frame].record) + ": " + cam.name + " image";
    // Undistorted as decoded, 8-bit interleaved BGR (remapping bytes is several times faster than
    // remapping float planes).
    const std::string_view jpeg = frames_[frame].jpeg[camera];
    io::DecodeChecks checks;
    checks.width = cam.width;
    checks.height = cam.height;
    checks.size_source = "the calibration's size";
    const at::Tensor hwc = io::hwc_bytes(io::decode_image(jpeg, what, cv::IMREAD_COLOR, checks));
    return undistort_image(hwc, cam.K, distortion_[camera]);
  }

  // LiDAR depth binned onto a width × height grid of this camera (native size or model input).
  at::Tensor depth_on_grid(size_t frame, size_t camera, int64_t width, int64_t height) const override {
    check(frame, camera);
    const FrameData& f = frames_[frame];
    if (f.lasers.empty()) return {};
    verify(frame);
    const at::Tensor points = points_of(frame);
    const auto& cam = info_.cameras[camera];
    const Eigen::Matrix4d cam_from_vehicle = geometry::invert_rigid(cam.ego_from_cam) *
                                             geometry::invert_rigid(f.world_from_vehicle_cam[camera]) * f.world_from_vehicle;
    return depth_from_points(points, cam_from_vehicle, cam.K, cam.width, cam.height, width, height);
  }

  void check(size_t frame, size_t camera) const {
    TORCH_CHECK(frame < frames_.size() && camera < info_.cameras.size(), "waymo scene ", info_.scene, ": view (", frame, ", ",
                camera, ") out of range");
  }
  void verify(size_t frame) const {
    if (crc_checked_[frame].load(std::memory_order_acquire)) return;
    check_record_crc(file_->data(), file_->size(), frames_[frame].span, frames_[frame].record, file_->path());
    crc_checked_[frame].store(true, std::memory_order_release);
  }

  // LiDAR points of a frame in the vehicle frame; the last few frames are kept (all cameras use them).
  at::Tensor points_of(size_t frame) const {
    {
      std::lock_guard<std::mutex> lock(cache_mutex_);
      for (auto it = cache_.begin(); it != cache_.end(); ++it) {
        if (it->first == frame) {
          cache_.splice(cache_.begin(), cache_, it);
          return cache_.front().second;
        }
      }
    }
    const FrameData& f = frames_[frame];
    const std::string& path = file_->path();
    std::vector<at::Tensor> parts;
    for (size_t l = 0; l < f.lasers.size(); ++l) {
      const Laser& laser = f.lasers[l];
      const LaserCalibration& calib = lasers_.at(laser.name);
      const std::string where = "record " + std::to_string(f.record) + ": Frame.lasers(" + laser_name(laser.name) + ")";
      MatrixFloat pose;
      const bool top = laser.name == kTop;
      if (top) {
        TRIG_CHECK(!laser.ri_return1.range_image_pose_compressed.empty(), path, where + ".ri_return1",
                   "the TOP range image has no range_image_pose_compressed (per-pixel poses)");
        pose = decode_matrix_float(laser.ri_return1.range_image_pose_compressed, path, where + ".ri_return1.range_image_pose_compressed");
      }
      const RangeImage* returns[2] = {&laser.ri_return1, both_returns_ ? &laser.ri_return2 : nullptr};
      for (int k = 0; k < 2; ++k) {
        if (returns[k] == nullptr || returns[k]->range_image_compressed.empty()) continue;
        const std::string w = where + (k == 0 ? ".ri_return1" : ".ri_return2") + ".range_image_compressed";
        const MatrixFloat ri = decode_matrix_float(returns[k]->range_image_compressed, path, w);
        parts.push_back(range_image_to_points(ri, calib, top ? &pose : nullptr, top ? &f.world_from_vehicle : nullptr, path, w));
      }
    }
    at::Tensor points = parts.empty() ? at::zeros({0, 3}, at::kDouble) : at::cat(parts);
    std::lock_guard<std::mutex> lock(cache_mutex_);
    cache_.emplace_front(frame, points);
    if (cache_.size() > 2) cache_.pop_back();
    return points;
  }

  std::shared_ptr<io::MappedFile> file_;
  SceneInfo info_;
  std::vector<FrameData> frames_;
  std::vector<std::vector<double>> distortion_;
  std::map<int64_t, LaserCalibration> lasers_;
  bool both_returns_;
  std::unique_ptr<std::atomic<bool>[]> crc_checked_;
  mutable std::mutex cache_mutex_;
  mutable std::list<std::pair<size_t, at::Tensor>> cache_;
};

int64_t lookup(const std::vector<std::string>& names, const std::string& name, const std::string& root, const std::string& field) {
  const std::string u = upper(trim(name));
  for (size_t i = 1; i < names.size(); ++i) {
    if (names[i] == u) return static_cast<int64_t>(i);
  }
  std::string known;
  for (size_t i = 1; i < names.size(); ++i) known += (i > 1 ? ", " : "") + names[i];
  TRIG_FAIL(root, field, "unknown name '", name, "' (known: ", known, ")");
}

std::string names_of(const std::vector<int64_t>& ids, std::string (*name)(int64_t)) {
  std::string out;
  for (const auto id : ids) out += (out.empty() ? "" : ", ") + name(id);
  return out.empty() ? "none" : out;
}

}  // namespace

Options parse_options(const ReaderOptions& o) {
  Options out;
  static const std::set<std::string> kKnown{"cameras", "frame_step", "lasers", "returns"};
  for (const auto& [key, value] : o.extra) {
    if (kKnown.count(key) == 0) TRIG_FAIL(o.root, "extra." + key, "unknown option for the waymo reader (known: cameras, frame_step, lasers, returns)");
  }
  if (const auto it = o.extra.find("cameras"); it != o.extra.end()) {
    out.cameras.clear();
    for (const auto& n : split_list(it->second)) {
      const int64_t id = lookup(camera_names(), n, o.root, "extra.cameras");
      TRIG_CHECK(std::find(out.cameras.begin(), out.cameras.end(), id) == out.cameras.end(), o.root, "extra.cameras",
                 "camera '", n, "' is listed twice");
      out.cameras.push_back(id);
    }
    TRIG_CHECK(!out.cameras.empty(), o.root, "extra.cameras", "must list at least one camera");
  }
  if (const auto it = o.extra.find("frame_step"); it != o.extra.end()) {
    TRIG_CHECK(parse_positive_int(it->second, out.frame_step), o.root, "extra.frame_step", "must be a positive integer, got '",
               it->second, "'");
  }
  if (const auto it = o.extra.find("lasers"); it != o.extra.end()) {
    out.lasers.clear();
    if (upper(trim(it->second)) == "ALL") {
      out.lasers = {kTop, kLaserFront, kLaserSideLeft, kLaserSideRight, kLaserRear};
    } else {
      for (const auto& n : split_list(it->second)) {
        const int64_t id = lookup(laser_names(), n, o.root, "extra.lasers");
        if (std::find(out.lasers.begin(), out.lasers.end(), id) == out.lasers.end()) out.lasers.push_back(id);
      }
    }
    TRIG_CHECK(!out.lasers.empty(), o.root, "extra.lasers", "must list at least one laser, or 'all'");
  }
  if (const auto it = o.extra.find("returns"); it != o.extra.end()) {
    TRIG_CHECK(it->second == "both" || it->second == "first", o.root, "extra.returns", "must be 'both' or 'first', got '",
               it->second, "'");
    out.both_returns = it->second == "both";
  }
  return out;
}

ScenePtr open_segment(const fs::path& path, const Options& options) {
  TORCH_CHECK(options.frame_step >= 1 && !options.cameras.empty(), "waymo::open_segment: bad options");
  auto file = std::make_shared<io::MappedFile>(path);
  const std::string name = file->path();
  const auto records = scan_tfrecord(file->data(), file->size(), name, /*check_data=*/false);
  TRIG_CHECK(!records.empty(), name, "", "no records (an empty TFRecord file)");

  SceneInfo info;
  info.dataset = "waymo";
  std::vector<FrameData> frames;
  std::vector<std::vector<double>> distortion;
  std::map<int64_t, LaserCalibration> laser_calibs;
  std::vector<CameraCalibration> first_calibs;  // per configured camera
  int64_t last_timestamp = std::numeric_limits<int64_t>::min();

  for (size_t k = 0; k < records.size(); k += static_cast<size_t>(options.frame_step)) {
    const RecordSpan& span = records[k];
    const std::string_view bytes(reinterpret_cast<const char*>(file->data() + span.offset), span.size);
    Frame fr;
    try {
      fr = parse_frame(bytes, name, static_cast<int64_t>(k));
    } catch (const Error&) {
      check_record_crc(file->data(), file->size(), span, k, name);  // a corrupt record reports its CRC
      throw;
    }
    const std::string rec = "record " + std::to_string(k);
    TRIG_CHECK(!fr.context_name.empty(), name, rec + ": Frame.context.name", "missing (the segment has no context name)");
    if (frames.empty()) {
      info.scene = fr.context_name;
    } else {
      TRIG_CHECK(fr.context_name == info.scene, name, rec + ": Frame.context.name", "'", fr.context_name,
                 "' differs from the first record's '", info.scene, "'");
    }
    TRIG_CHECK(fr.timestamp_micros > last_timestamp, name, rec + ": Frame.timestamp_micros", "records are not in increasing time order");
    last_timestamp = fr.timestamp_micros;
    TRIG_CHECK(fr.pose.size() == 16, name, rec + ": Frame.pose", "missing (the frame has no vehicle pose)");
    FrameData fd;
    fd.record = k;
    fd.span = span;
    fd.world_from_vehicle = to_matrix(fr.pose);
    TRIG_CHECK(geometry::is_rigid(fd.world_from_vehicle), name, rec + ": Frame.pose", "is not a rigid transform");

    // Cameras: calibration (from the first kept frame; later frames must agree) and image.
    for (size_t c = 0; c < options.cameras.size(); ++c) {
      const int64_t id = options.cameras[c];
      const std::string cname = camera_name(id);
      const CameraCalibration* calib = nullptr;
      for (const auto& cc : fr.camera_calibrations) {
        if (cc.name == id) calib = &cc;
      }
      if (calib == nullptr) {
        std::vector<int64_t> have;
        for (const auto& cc : fr.camera_calibrations) have.push_back(cc.name);
        TRIG_FAIL(name, rec + ": Frame.context.camera_calibrations", "no calibration for camera ", cname, " (the frame has ",
                  names_of(have, camera_name), ")");
      }
      const std::string cw = rec + ": Frame.context.camera_calibrations(" + cname + ")";
      if (frames.empty()) {
        TRIG_CHECK(calib->intrinsic.size() == 9, name, cw + ".intrinsic", "missing");
        TRIG_CHECK(calib->intrinsic[0] > 0 && calib->intrinsic[1] > 0, name, cw + ".intrinsic", "focal lengths must be positive");
        TRIG_CHECK(calib->extrinsic.size() == 16, name, cw + ".extrinsic", "missing");
        io::check_image_size(calib->width, calib->height, name, cw);
        const Eigen::Matrix4d vehicle_from_cam = to_matrix(calib->extrinsic);
        TRIG_CHECK(geometry::is_rigid(vehicle_from_cam), name, cw + ".extrinsic", "is not a rigid transform");
        CameraInfo ci;
        ci.name = cname;
        ci.width = calib->width;
        ci.height = calib->height;
        ci.K = intrinsic_matrix(*calib);
        ci.ego_from_cam = vehicle_from_cam * waymo_cam_from_opencv();
        info.cameras.push_back(ci);
        distortion.push_back(distortion_coeffs(*calib));
        first_calibs.push_back(*calib);
      } else {
        const auto& f0 = first_calibs[c];
        TRIG_CHECK(f0.intrinsic == calib->intrinsic && f0.extrinsic == calib->extrinsic && f0.width == calib->width &&
                       f0.height == calib->height,
                   name, cw, "differs from the calibration of record ", frames.front().record, " (a changing rig is not supported)");
      }
      const CameraImage* image = nullptr;
      for (const auto& im : fr.images) {
        if (im.name == id) image = &im;
      }
      if (image == nullptr) {
        std::vector<int64_t> have;
        for (const auto& im : fr.images) have.push_back(im.name);
        TRIG_FAIL(name, rec + ": Frame.images", "no image for camera ", cname, " (the frame has ", names_of(have, camera_name), ")");
      }
      const std::string iw = rec + ": Frame.images(" + cname + ")";
      TRIG_CHECK(!image->image.empty(), name, iw + ".image", "empty (no JPEG bytes)");
      TRIG_CHECK(image->pose.size() == 16, name, iw + ".pose", "missing (the camera image has no vehicle pose)");
      const Eigen::Matrix4d pose = to_matrix(image->pose);
      TRIG_CHECK(geometry::is_rigid(pose), name, iw + ".pose", "is not a rigid transform");
      fd.jpeg.push_back(image->image);
      fd.world_from_vehicle_cam.push_back(pose);
    }

    // Lasers: the configured ones that carry a range image in this frame.
    for (const auto& laser : fr.lasers) {
      if (std::find(options.lasers.begin(), options.lasers.end(), laser.name) == options.lasers.end()) continue;
      if (laser.ri_return1.range_image_compressed.empty() && laser.ri_return2.range_image_compressed.empty()) continue;
      const std::string lname = laser_name(laser.name);
      const LaserCalibration* calib = nullptr;
      for (const auto& lc : fr.laser_calibrations) {
        if (lc.name == laser.name) calib = &lc;
      }
      TRIG_CHECK(calib != nullptr, name, rec + ": Frame.context.laser_calibrations", "no calibration for laser ", lname);
      TRIG_CHECK(calib->extrinsic.size() == 16, name, rec + ": Frame.context.laser_calibrations(" + lname + ").extrinsic", "missing");
      laser_calibs[laser.name] = *calib;
      fd.lasers.push_back(laser);
    }
    FrameInfo fi;
    fi.timestamp_us = fr.timestamp_micros;
    fi.world_from_ego = fd.world_from_vehicle;
    for (const auto& cam : info.cameras) fi.images.push_back(name + "#" + rec + "/" + cam.name);
    if (!fd.lasers.empty()) fi.depth.assign(info.cameras.size(), name + "#" + rec + "/lidar");
    info.frames.push_back(std::move(fi));
    frames.push_back(std::move(fd));
  }
  return std::make_shared<WaymoScene>(std::move(file), std::move(info), std::move(frames), std::move(distortion),
                                      std::move(laser_calibs), options.both_returns);
}

std::vector<ScenePtr> open_dataset(const ReaderOptions& o) {
  const Options options = parse_options(o);
  TRIG_CHECK(!o.root.empty(), "", "root", "the waymo reader needs a root (a folder of .tfrecord segments, or one file)");
  std::error_code ec;
  fs::path search = o.root;
  std::vector<std::string> wanted;
  if (!o.split.empty()) {
    if (fs::is_directory(search / o.split, ec)) {
      search /= o.split;
    } else {
      TRIG_CHECK(fs::is_regular_file(o.split, ec), o.split, "split",
                 "is neither a folder under the root (e.g. 'validation') nor a list file of segment names");
      wanted = reader_support::read_scene_list(o.split);  // strict: names the file and line
    }
  }
  std::vector<fs::path> files;
  if (fs::is_regular_file(search, ec)) {
    files.push_back(search);
  } else {
    TRIG_CHECK(fs::is_directory(search, ec), search.string(), "root", "not found");
    for (auto it = fs::recursive_directory_iterator(search, fs::directory_options::follow_directory_symlink, ec);
         it != fs::recursive_directory_iterator(); it.increment(ec)) {
      if (ec) break;
      if (it->is_regular_file(ec) && it->path().extension() == ".tfrecord") files.push_back(it->path());
    }
    TRIG_CHECK(!ec, search.string(), "root", "cannot list: ", ec.message());
    std::sort(files.begin(), files.end());
  }
  TRIG_CHECK(!files.empty(), search.string(), "root", "no .tfrecord files found");
  if (!wanted.empty()) {
    std::vector<fs::path> picked;
    for (const auto& w : wanted) {
      std::vector<fs::path> match;
      for (const auto& f : files) {
        if (f.filename().string().find(w) != std::string::npos) match.push_back(f);
      }
      TRIG_CHECK(!match.empty(), o.split, "", "segment '", w, "' has no .tfrecord under ", search.string());
      TRIG_CHECK(match.size() == 1, o.split, "", "segment '", w, "' matches ", match.size(), " files under ", search.string());
      picked.push_back(match.front());
    }
    files = picked;
  }
  std::vector<ScenePtr> scenes;
  for (const auto& f : files) {
    if (o.max_scenes > 0 && static_cast<int64_t>(scenes.size()) >= o.max_scenes) break;
    scenes.push_back(open_segment(f, options));
  }
  return scenes;
}

}  // namespace trig::data::waymo

namespace trig::data {
void register_waymo_reader() { register_reader("waymo", waymo::open_dataset); }
}  // namespace trig::data
