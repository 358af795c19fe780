#include "trig/data/datasets/ddad.h"

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>
#include <zip.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <list>
#include <map>
#include <mutex>
#include <set>
#include <sstream>

#include "trig/core/error.h"
#include "trig/core/profiling.h"
#include "trig/data/lidar.h"
#include "trig/geometry/transform.h"
#include "trig/io/json.h"
#include "trig/io/file.h"
#include "trig/io/image.h"
#include "trig/io/image_decode.h"
#include "trig/io/resample.h"
#include "trig/data/datasets/reader_support.h"
#include "trig/data/datasets/text.h"

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace trig::data {

// ---- undistortion (shared with the Waymo reader) ----------------------------------------------------
namespace {

struct UndistortMaps {
  cv::Mat map1, map2;
};

// OpenCV's 4, 5 or 8 coefficients: pad with zeros to 8.
std::vector<double> padded_coeffs(const std::vector<double>& coeffs) {
  std::vector<double> c = coeffs;
  for (const size_t n : {4u, 5u, 8u}) {
    if (c.size() <= n) {
      c.resize(n, 0.0);
      return c;
    }
  }
  TORCH_CHECK(false, "undistort_image: at most 8 distortion coefficients (k1 k2 p1 p2 k3 k4 k5 k6), got ", coeffs.size());
}

// A few maps are kept (one Waymo segment has 5 cameras; a map for 1920×1280 is ~15 MB).
std::shared_ptr<const UndistortMaps> undistort_maps(const Eigen::Matrix3d& K, const std::vector<double>& coeffs, int width,
                                                     int height) {
  static std::mutex mutex;
  static std::list<std::pair<std::vector<double>, std::shared_ptr<const UndistortMaps>>> cache;
  constexpr size_t kCapacity = 6;
  std::vector<double> key(K.data(), K.data() + 9);
  key.insert(key.end(), coeffs.begin(), coeffs.end());
  key.push_back(width);
  key.push_back(height);
  {
    std::lock_guard<std::mutex> lock(mutex);
    for (auto it = cache.begin(); it != cache.end(); ++it) {
      if (it->first == key) {
        cache.splice(cache.begin(), cache, it);
        return cache.front().second;
      }
    }
  }
  // The map of cv::initUndistortRectifyMap(K, D, I, K) (written here: calib3d is not a dependency):
  // output pixel (u, v) → normalised pinhole ray (x, y) → OpenCV's distortion model → source pixel.
  const double fx = K(0, 0), fy = K(1, 1), cx = K(0, 2), cy = K(1, 2), s = K(0, 1);
  const double k1 = coeffs[0], k2 = coeffs[1], p1 = coeffs[2], p2 = coeffs[3], k3 = coeffs.size() > 4 ? coeffs[4] : 0.0;
  const double k4 = coeffs.size() > 5 ? coeffs[5] : 0.0, k5 = coeffs.size() > 6 ? coeffs[6] : 0.0,
               k6 = coeffs.size() > 7 ? coeffs[7] : 0.0;
  cv::Mat map(height, width, CV_32FC2);
  for (int v = 0; v < height; ++v) {
    auto* row = map.ptr<cv::Vec2f>(v);
    const double y = (v - cy) / fy;
    for (int u = 0; u < width; ++u) {
      const double x = (u - cx - s * y) / fx;
      const double r2 = x * x + y * y, r4 = r2 * r2, r6 = r4 * r2;
      const double radial = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6);
      const double xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
      const double yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
      row[u] = cv::Vec2f(static_cast<float>(fx * xd + s * yd + cx), static_cast<float>(fy * yd + cy));
    }
  }
  auto maps = std::make_shared<UndistortMaps>();
  cv::convertMaps(map, cv::Mat(), maps->map1, maps->map2, CV_16SC2);
  std::lock_guard<std::mutex> lock(mutex);
  cache.emplace_front(std::move(key), maps);
  if (cache.size() > kCapacity) cache.pop_back();
  return maps;
}

}  // namespace

at::Tensor undistort_image(const at::Tensor& image, const Eigen::Matrix3d& K, const std::vector<double>& coeffs) {
  const bool planar = image.defined() && image.dim() == 3 && image.size(0) == 3 && image.is_floating_point();
  const bool interleaved = image.defined() && image.dim() == 3 && image.size(2) == 3 && image.scalar_type() == at::kByte;
  TORCH_CHECK(planar || interleaved, "undistort_image: expected float [3,H,W] or uint8 [H,W,3], got ",
              image.defined() ? image.sizes() : at::IntArrayRef{});
  if (std::all_of(coeffs.begin(), coeffs.end(), [](double c) { return c == 0.0; })) return image;
  StageTimer timer(Stage::kUndistort);
  const auto c = padded_coeffs(coeffs);
  if (interleaved) {
    const at::Tensor src = image.contiguous();
    const int h = static_cast<int>(src.size(0)), w = static_cast<int>(src.size(1));
    const auto maps = undistort_maps(K, c, w, h);
    at::Tensor dst = at::empty_like(src);
    const cv::Mat s(h, w, CV_8UC3, src.data_ptr());
    cv::Mat d(h, w, CV_8UC3, dst.data_ptr());
    cv::remap(s, d, maps->map1, maps->map2, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
    return dst;
  }
  const at::Tensor src = image.to(at::kFloat).contiguous();
  const int h = static_cast<int>(src.size(1)), w = static_cast<int>(src.size(2));
  const auto maps = undistort_maps(K, c, w, h);
  at::Tensor dst = at::empty_like(src);
  for (int ch = 0; ch < 3; ++ch) {
    const cv::Mat s(h, w, CV_32F, src[ch].data_ptr());
    cv::Mat d(h, w, CV_32F, dst[ch].data_ptr());
    cv::remap(s, d, maps->map1, maps->map2, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  }
  return dst;
}

namespace ddad {
namespace {


const char* kind_of(const json& j) { return io::json_kind(j); }

std::string join(const std::string& where, const std::string& key) { return where.empty() ? key : where + "." + key; }

// Typed access to the protobuf-JSON rendering of DGP's messages. Objects and strings that the reader
// needs are required; numbers that protobuf-JSON omits when they equal their default are 0 when
// absent (reference/datasets.md §4.1), but a present number of the wrong type is an error.
struct Json {
  std::string file;

  json parse(const fs::path& path) const { return io::parse_json(io::read_file(path), file); }
  const json& require(const json& obj, const std::string& key, const std::string& where) const {
    TRIG_CHECK(obj.is_object(), file, where, "expected an object, got ", kind_of(obj));
    const auto it = obj.find(key);
    TRIG_CHECK(it != obj.end(), file, join(where, key), "required key is missing");
    return *it;
  }
  const json& object(const json& obj, const std::string& key, const std::string& where) const {
    const auto& v = require(obj, key, where);
    TRIG_CHECK(v.is_object(), file, join(where, key), "expected an object, got ", kind_of(v));
    return v;
  }
  const json& array(const json& obj, const std::string& key, const std::string& where) const {
    const auto& v = require(obj, key, where);
    TRIG_CHECK(v.is_array(), file, join(where, key), "expected a list, got ", kind_of(v));
    return v;
  }
  std::string string(const json& obj, const std::string& key, const std::string& where) const {
    const auto& v = require(obj, key, where);
    TRIG_CHECK(v.is_string(), file, join(where, key), "expected a string, got ", kind_of(v));
    return v.get<std::string>();
  }
  std::string string_value(const json& v, const std::string& field) const {
    TRIG_CHECK(v.is_string(), file, field, "expected a string, got ", kind_of(v));
    return v.get<std::string>();
  }
  double number(const json& obj, const std::string& key, const std::string& where) const {
    TRIG_CHECK(obj.is_object(), file, where, "expected an object, got ", kind_of(obj));
    const auto it = obj.find(key);
    if (it == obj.end()) return 0.0;
    TRIG_CHECK(it->is_number(), file, join(where, key), "expected a number, got ", kind_of(*it));
    const double v = it->get<double>();
    TRIG_CHECK(std::isfinite(v), file, join(where, key), "is not finite");
    return v;
  }
  // uint64/int64 are strings in protobuf-JSON; 32-bit integers are numbers. Absent = 0.
  int64_t integer(const json& obj, const std::string& key, const std::string& where) const {
    TRIG_CHECK(obj.is_object(), file, where, "expected an object, got ", kind_of(obj));
    const auto it = obj.find(key);
    if (it == obj.end()) return 0;
    if (it->is_number_integer()) return io::json_integer(*it, file, join(where, key));
    if (it->is_string()) {
      const std::string s = it->get<std::string>();
      size_t used = 0;
      int64_t v = 0;
      try {
        v = std::stoll(s, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      TRIG_CHECK(used == s.size() && !s.empty(), file, join(where, key), "expected an integer, got the string '", s, "'");
      return v;
    }
    TRIG_FAIL(file, join(where, key), "expected an integer, got ", kind_of(*it));
  }
  bool boolean(const json& obj, const std::string& key, const std::string& where) const {
    const auto it = obj.find(key);
    if (it == obj.end()) return false;
    TRIG_CHECK(it->is_boolean(), file, join(where, key), "expected a boolean, got ", kind_of(*it));
    return it->get<bool>();
  }
  // DGP Pose {translation{x,y,z}, rotation{qw,qx,qy,qz}} → a_from_b 4×4 (x_ref = R·x + t).
  Eigen::Matrix4d pose(const json& obj, const std::string& key, const std::string& where) const {
    return pose_value(object(obj, key, where), join(where, key));
  }
  Eigen::Matrix4d pose_value(const json& p, const std::string& field) const {
    TRIG_CHECK(p.is_object(), file, field, "expected an object, got ", kind_of(p));
    const auto& t = object(p, "translation", field);
    const auto& r = object(p, "rotation", field);
    const std::string tf = field + ".translation", rf = field + ".rotation";
    const Eigen::Vector3d tr(number(t, "x", tf), number(t, "y", tf), number(t, "z", tf));
    const Eigen::Vector4d q(number(r, "qw", rf), number(r, "qx", rf), number(r, "qy", rf), number(r, "qz", rf));
    TRIG_CHECK(std::abs(q.norm() - 1.0) < 1e-3, file, rf, "quaternion (qw,qx,qy,qz) has norm ", q.norm(),
               "; a unit quaternion is expected");
    return geometry::rigid_from_quat_wxyz(q, tr);
  }
};

// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's algorithm).
int64_t days_from_civil(int64_t y, int64_t m, int64_t d) {
  y -= m <= 2;
  const int64_t era = (y >= 0 ? y : y - 399) / 400;
  const int64_t yoe = y - era * 400;
  const int64_t doy = (153 * (m + (m > 2 ? -3 : 9)) + 2) / 5 + d - 1;
  const int64_t doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
  return era * 146097 + doe - 719468;
}

}  // namespace

int64_t parse_timestamp_us(const std::string& s, const std::string& file, const std::string& field) {
  const auto fail = [&]() -> int64_t {
    TRIG_FAIL(file, field, "expected an RFC-3339 UTC time 'YYYY-MM-DDTHH:MM:SS[.f]Z', got '", s, "'");
  };
  const auto digits = [&](size_t pos, size_t n, int64_t& out) {
    if (pos + n > s.size()) return false;
    out = 0;
    for (size_t i = pos; i < pos + n; ++i) {
      if (!std::isdigit(static_cast<unsigned char>(s[i]))) return false;
      out = out * 10 + (s[i] - '0');
    }
    return true;
  };
  int64_t y, mo, d, h, mi, se;
  if (!digits(0, 4, y) || s.size() < 20 || s[4] != '-' || !digits(5, 2, mo) || s[7] != '-' || !digits(8, 2, d) ||
      (s[10] != 'T' && s[10] != 't') || !digits(11, 2, h) || s[13] != ':' || !digits(14, 2, mi) || s[16] != ':' ||
      !digits(17, 2, se)) {
    return fail();
  }
  size_t pos = 19;
  int64_t micros = 0;
  if (pos < s.size() && s[pos] == '.') {
    ++pos;
    size_t n = 0;
    int64_t scale = 100000;
    while (pos < s.size() && std::isdigit(static_cast<unsigned char>(s[pos]))) {
      micros += (s[pos] - '0') * scale;
      scale /= 10;
      ++pos;
      ++n;
    }
    if (n == 0 || n > 9) return fail();
  }
  if (pos + 1 != s.size() || (s[pos] != 'Z' && s[pos] != 'z')) return fail();
  static const int kDays[] = {31, 29, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
  if (mo < 1 || mo > 12 || d < 1 || d > kDays[mo - 1] || h > 23 || mi > 59 || se > 60) return fail();
  const int64_t days = days_from_civil(y, mo, d);
  return ((days * 24 + h) * 60 + mi) * 60 * 1000000 + se * 1000000 + micros;
}

// ---- .npy / .npz -----------------------------------------------------------------------------------
namespace {

// The header of a .npy is a Python dict literal of strings, booleans and tuples of integers.
struct NpyHeader {
  std::string descr;
  bool fortran_order = false;
  std::vector<int64_t> shape;
};

class HeaderParser {
 public:
  HeaderParser(std::string_view text, std::string file, std::string member)
      : s_(text), file_(std::move(file)), member_(std::move(member)) {}

  NpyHeader parse() {
    NpyHeader h;
    bool has_descr = false, has_order = false, has_shape = false;
    expect('{');
    while (true) {
      skip_space();
      if (peek() == '}') {
        ++pos_;
        break;
      }
      const std::string key = quoted();
      expect(':');
      skip_space();
      if (key == "descr") {
        if (peek() == '[') fail("structured (record) dtypes are not supported; a plain '<f4' or '<f8' array is expected");
        h.descr = quoted();
        has_descr = true;
      } else if (key == "fortran_order") {
        h.fortran_order = boolean();
        has_order = true;
      } else if (key == "shape") {
        h.shape = tuple();
        has_shape = true;
      } else {
        fail("unexpected header key '" + key + "'");
      }
      skip_space();
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      expect('}');
      break;
    }
    if (!has_descr) fail("header has no 'descr'");
    if (!has_order) fail("header has no 'fortran_order'");
    if (!has_shape) fail("header has no 'shape'");
    return h;
  }

 private:
  [[noreturn]] void fail(const std::string& why) const {
    TRIG_FAIL(file_, member_, "malformed .npy header (", why, "): ", std::string(s_));
  }
  char peek() const { return pos_ < s_.size() ? s_[pos_] : '\0'; }
  void skip_space() {
    while (pos_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[pos_]))) ++pos_;
  }
  void expect(char c) {
    skip_space();
    if (peek() != c) fail(std::string("expected '") + c + "'");
    ++pos_;
  }
  std::string quoted() {
    skip_space();
    const char q = peek();
    if (q != '\'' && q != '"') fail("expected a quoted string");
    const size_t end = s_.find(q, pos_ + 1);
    if (end == std::string_view::npos) fail("unterminated string");
    std::string out(s_.substr(pos_ + 1, end - pos_ - 1));
    pos_ = end + 1;
    return out;
  }
  bool boolean() {
    if (s_.substr(pos_, 4) == "True") {
      pos_ += 4;
      return true;
    }
    if (s_.substr(pos_, 5) == "False") {
      pos_ += 5;
      return false;
    }
    fail("fortran_order must be True or False");
  }
  std::vector<int64_t> tuple() {
    expect('(');
    std::vector<int64_t> out;
    while (true) {
      skip_space();
      if (peek() == ')') {
        ++pos_;
        return out;
      }
      if (!std::isdigit(static_cast<unsigned char>(peek()))) fail("shape must be a tuple of non-negative integers");
      int64_t v = 0;
      while (std::isdigit(static_cast<unsigned char>(peek()))) {
        if (v > (std::numeric_limits<int64_t>::max() - 9) / 10) fail("shape entry too large");
        v = v * 10 + (s_[pos_++] - '0');
      }
      skip_space();
      if (peek() == 'L') ++pos_;  // Python 2 longs
      out.push_back(v);
      skip_space();
      if (peek() == ',') {
        ++pos_;
      } else if (peek() != ')') {
        fail("expected ',' or ')' in shape");
      }
    }
  }

  std::string_view s_;
  size_t pos_ = 0;
  std::string file_, member_;
};

struct ZipCloser {
  void operator()(zip_t* z) const {
    if (z != nullptr) zip_discard(z);
  }
};
struct ZipFileCloser {
  void operator()(zip_file_t* f) const {
    if (f != nullptr) zip_fclose(f);
  }
};

}  // namespace

at::Tensor parse_npy(std::string_view b, const std::string& file, const std::string& member) {
  static const char kMagic[] = "\x93NUMPY";
  TRIG_CHECK(b.size() >= 10 && std::memcmp(b.data(), kMagic, 6) == 0, file, member,
             "not a .npy array (bad magic; expected \\x93NUMPY)");
  const auto major = static_cast<uint8_t>(b[6]), minor = static_cast<uint8_t>(b[7]);
  TRIG_CHECK((major >= 1 && major <= 3) && minor == 0, file, member, "unsupported .npy version ", int(major), ".", int(minor));
  size_t header_len = 0, offset = 0;
  if (major == 1) {
    header_len = static_cast<uint8_t>(b[8]) | (static_cast<size_t>(static_cast<uint8_t>(b[9])) << 8);
    offset = 10;
  } else {
    TRIG_CHECK(b.size() >= 12, file, member, "truncated .npy header");
    header_len = 0;
    for (int i = 0; i < 4; ++i) header_len |= static_cast<size_t>(static_cast<uint8_t>(b[8 + i])) << (8 * i);
    offset = 12;
  }
  TRIG_CHECK(header_len <= b.size() - offset, file, member, "truncated .npy header (", header_len, " header bytes declared, ",
             b.size() - offset, " present)");
  const NpyHeader h = HeaderParser(b.substr(offset, header_len), file, member).parse();
  offset += header_len;
  at::ScalarType type;
  size_t item = 0;
  if (h.descr == "<f8") {
    type = at::kDouble;
    item = 8;
  } else if (h.descr == "<f4") {
    type = at::kFloat;
    item = 4;
  } else {
    TRIG_FAIL(file, member, "unsupported dtype '", h.descr, "' (little-endian float32 '<f4' or float64 '<f8' expected)");
  }
  TRIG_CHECK(!h.fortran_order, file, member, "Fortran-ordered arrays are not supported (fortran_order must be False)");
  size_t count = 1;
  for (const int64_t d : h.shape) {
    TRIG_CHECK(d == 0 || count <= std::numeric_limits<size_t>::max() / 8 / static_cast<size_t>(d), file, member,
               "shape too large");
    count *= static_cast<size_t>(d);
  }
  const size_t want = count * item, have = b.size() - offset;
  TRIG_CHECK(have >= want, file, member, "truncated data: shape needs ", want, " bytes, ", have, " present");
  TRIG_CHECK(have == want, file, member, have - want, " trailing bytes after the array data");
  at::Tensor out = at::empty(h.shape, at::TensorOptions().dtype(type));
  if (want > 0) std::memcpy(out.data_ptr(), b.data() + offset, want);
  return out;
}

std::string read_zip_member(const fs::path& archive, const std::string& member) {
  const std::string name = archive.string();
  std::error_code ec;
  TRIG_CHECK(fs::is_regular_file(archive, ec), name, "", fs::exists(archive, ec) ? "not a regular file" : "file not found");
  int code = 0;
  std::unique_ptr<zip_t, ZipCloser> z(zip_open(name.c_str(), ZIP_RDONLY, &code));
  if (!z) {
    zip_error_t err;
    zip_error_init_with_code(&err, code);
    const std::string why = zip_error_strerror(&err);
    zip_error_fini(&err);
    TRIG_FAIL(name, "", "cannot open as a ZIP (.npz) archive: ", why);
  }
  const zip_int64_t index = zip_name_locate(z.get(), member.c_str(), 0);
  if (index < 0) {
    std::string members;
    const zip_int64_t n = zip_get_num_entries(z.get(), 0);
    for (zip_int64_t i = 0; i < n && i < 20; ++i) {
      const char* m = zip_get_name(z.get(), static_cast<zip_uint64_t>(i), 0);
      members += (members.empty() ? "" : ", ") + std::string(m ? m : "?");
    }
    TRIG_FAIL(name, member, "member not found in the archive (members: ", members.empty() ? "none" : members, ")");
  }
  zip_stat_t st;
  zip_stat_init(&st);
  TRIG_CHECK(zip_stat_index(z.get(), static_cast<zip_uint64_t>(index), 0, &st) == 0 && (st.valid & ZIP_STAT_SIZE), name,
             member, "cannot stat the member: ", zip_strerror(z.get()));
  // A DDAD point cloud member is a few MB; the header's size is only a claim (found by fuzz_npy_npz:
  // a 1.7 GB claim was allocated up front), so the buffer grows with the bytes actually inflated.
  constexpr zip_uint64_t kMaxMemberBytes = zip_uint64_t(512) << 20;
  TRIG_CHECK(st.size <= kMaxMemberBytes, name, member, "member too large (", st.size, " bytes; the limit is ",
             kMaxMemberBytes, ")");
  std::unique_ptr<zip_file_t, ZipFileCloser> f(zip_fopen_index(z.get(), static_cast<zip_uint64_t>(index), 0));
  TRIG_CHECK(f != nullptr, name, member, "cannot open the member: ", zip_strerror(z.get()));
  const size_t expected = static_cast<size_t>(st.size);
  std::string out;
  size_t done = 0;
  while (done < expected) {
    out.resize(std::min(expected, std::max<size_t>(2 * done, 1 << 20)));
    const zip_int64_t got = zip_fread(f.get(), out.data() + done, out.size() - done);
    TRIG_CHECK(got >= 0, name, member, "cannot read the member: ", zip_file_strerror(f.get()));
    if (got == 0) break;
    done += static_cast<size_t>(got);
  }
  out.resize(done);
  TRIG_CHECK(done == expected, name, member, "member is truncated (", done, " of ", expected, " bytes)");
  // Reading to the end lets libzip check the CRC; one more read reports a mismatch.
  char extra;
  TRIG_CHECK(zip_fread(f.get(), &extra, 1) == 0, name, member, "cannot read the member: ", zip_file_strerror(f.get()));
  return out;
}

at::Tensor read_npz_points(const fs::path& path) {
  const std::string name = path.string();
  const at::Tensor a = parse_npy(read_zip_member(path, "data.npy"), name, "data.npy");
  TRIG_CHECK(a.dim() == 2 && a.size(1) >= 3, name, "data.npy", "expected a point array [N, C>=3] (X, Y, Z, ...), got shape ",
             a.sizes());
  return a.to(at::kDouble);
}

// ---- scenes ----------------------------------------------------------------------------------------
namespace {

struct CameraCalib {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  std::vector<double> distortion;  // OpenCV order, empty = none
  Eigen::Matrix4d ego_from_sensor = Eigen::Matrix4d::Identity();
  bool is_camera = false;
};

struct Calibration {
  std::map<std::string, CameraCalib> sensors;  // by upper-case name
};

Calibration read_calibration(const fs::path& path) {
  const Json j{path.string()};
  const json root = j.parse(path);
  TRIG_CHECK(root.is_object(), j.file, "", "expected a JSON object, got ", kind_of(root));
  const auto& names = j.array(root, "names", "");
  const auto& intr = j.array(root, "intrinsics", "");
  const auto& extr = j.array(root, "extrinsics", "");
  TRIG_CHECK(intr.size() == names.size() && extr.size() == names.size(), j.file, "intrinsics",
             "names, intrinsics and extrinsics must have equal lengths, got ", names.size(), ", ", intr.size(), ", ",
             extr.size());
  Calibration c;
  for (size_t i = 0; i < names.size(); ++i) {
    const std::string idx = "[" + std::to_string(i) + "]";
    const std::string name = j.string_value(names[i], "names" + idx);
    const std::string iw = "intrinsics" + idx;
    const auto& in = intr[i];
    TRIG_CHECK(in.is_object(), j.file, iw, "expected an object, got ", kind_of(in));
    TRIG_CHECK(extr[i].is_object(), j.file, "extrinsics" + idx, "expected an object, got ", kind_of(extr[i]));
    CameraCalib s;
    const double fx = j.number(in, "fx", iw), fy = j.number(in, "fy", iw);
    s.is_camera = fx != 0.0 || fy != 0.0;
    if (s.is_camera) {
      TRIG_CHECK(fx > 0 && fy > 0, j.file, iw, "focal lengths must be positive, got fx=", fx, ", fy=", fy);
      s.K << fx, j.number(in, "skew", iw), j.number(in, "cx", iw), 0, fy, j.number(in, "cy", iw), 0, 0, 1;
      TRIG_CHECK(!j.boolean(in, "fisheye", iw), j.file, iw + ".fisheye", "fisheye cameras are not supported");
      for (const char* unsupported : {"s1", "s2", "s3", "s4", "taux", "tauy"}) {
        TRIG_CHECK(j.number(in, unsupported, iw) == 0.0, j.file, join(iw, unsupported),
                   "thin-prism / tilt distortion is not supported");
      }
      std::vector<double> d;
      for (const char* k : {"k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"}) d.push_back(j.number(in, k, iw));
      while (!d.empty() && d.back() == 0.0) d.pop_back();
      if (!d.empty()) s.distortion = d;
    }
    s.ego_from_sensor = j.pose_value(extr[i], "extrinsics" + idx);
    TRIG_CHECK(geometry::is_rigid(s.ego_from_sensor), j.file, "extrinsics" + idx, "is not a rigid transform");
    TRIG_CHECK(c.sensors.emplace(upper(name), s).second, j.file, "names" + idx, "duplicate sensor name '", name, "'");
  }
  return c;
}

// One camera view of a frame, beyond what FrameInfo holds.
struct ViewExtra {
  Eigen::Matrix4d world_from_cam = Eigen::Matrix4d::Identity();  // the camera datum's own pose
};

struct FrameExtra {
  std::string lidar;  // "" = no point cloud in this sample
  Eigen::Matrix4d world_from_lidar = Eigen::Matrix4d::Identity();
  std::vector<ViewExtra> views;
};

// Keeps the point clouds of the last few frames: the cameras of a frame share one cloud.
class PointCache {
 public:
  at::Tensor get(size_t frame, const std::function<at::Tensor()>& load) const {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      for (auto it = items_.begin(); it != items_.end(); ++it) {
        if (it->first == frame) {
          items_.splice(items_.begin(), items_, it);
          return items_.front().second;
        }
      }
    }
    at::Tensor points = load();
    std::lock_guard<std::mutex> lock(mutex_);
    items_.emplace_front(frame, points);
    if (items_.size() > kCapacity) items_.pop_back();
    return points;
  }

 private:
  static constexpr size_t kCapacity = 3;
  mutable std::mutex mutex_;
  mutable std::list<std::pair<size_t, at::Tensor>> items_;
};

class DdadScene final : public GridScene {
 public:
  DdadScene(SceneInfo info, std::vector<FrameExtra> extra, std::vector<std::vector<double>> distortion)
      : info_(std::move(info)), extra_(std::move(extra)), distortion_(std::move(distortion)) {}

  const SceneInfo& info() const override { return info_; }

  at::Tensor image(size_t frame, size_t camera) const override {
    check(frame, camera);
    const auto& cam = info_.cameras[camera];
    const std::string& path = info_.frames[frame].images[camera];
    at::Tensor img = io::read_image_rgb(path);
    TRIG_CHECK(img.size(1) == cam.height && img.size(2) == cam.width, path, "", "image is ", img.size(2), "x", img.size(1),
               ", the scene declares ", cam.width, "x", cam.height, " for ", cam.name);
    if (!distortion_[camera].empty()) img = undistort_image(img, cam.K, distortion_[camera]);
    return img;
  }

  at::Tensor image_on_grid(size_t frame, size_t camera, int64_t width, int64_t height, bool reduced) const override {
    check(frame, camera);
    const auto& cam = info_.cameras[camera];
    const std::string& path = info_.frames[frame].images[camera];
    if (distortion_[camera].empty()) return io::read_image_rgb_resized(path, cam.width, cam.height, width, height, reduced);
    // Undistortion needs the full-size pixels: remapped as bytes, then resized from them.
    return io::resample_bicubic_aa(undistort_image(decode_bgr(path, cam), cam.K, distortion_[camera]).contiguous(), height,
                                   width);
  }

  at::Tensor depth(size_t frame, size_t camera) const override {
    const auto& cam = info_.cameras.at(camera);
    return depth_on_grid(frame, camera, cam.width, cam.height);
  }

 private:
  // LiDAR depth binned onto a width × height grid of this camera (native size or model input).
  at::Tensor depth_on_grid(size_t frame, size_t camera, int64_t width, int64_t height) const override {
    check(frame, camera);
    const FrameExtra& fx = extra_[frame];
    if (fx.lidar.empty()) return {};
    const at::Tensor points = cache_.get(frame, [&] { return read_npz_points(fx.lidar); });
    const auto& cam = info_.cameras[camera];
    const Eigen::Matrix4d cam_from_lidar = geometry::invert_rigid(fx.views[camera].world_from_cam) * fx.world_from_lidar;
    return depth_from_points(points, cam_from_lidar, cam.K, cam.width, cam.height, width, height);
  }

  // [H,W,3] uint8 BGR at the declared size (DDAD's images are 8-bit colour).
  static at::Tensor decode_bgr(const std::string& path, const CameraInfo& cam) {
    io::DecodeChecks checks;
    checks.width = cam.width;
    checks.height = cam.height;
    checks.size_source = "the scene declares it for " + cam.name;
    return io::hwc_bytes(io::decode_image(io::read_file(path), path, cv::IMREAD_COLOR, checks));
  }

  void check(size_t frame, size_t camera) const {
    TORCH_CHECK(frame < info_.frames.size() && camera < info_.cameras.size(), "ddad scene ", info_.scene, ": view (", frame,
                ", ", camera, ") out of range (", info_.frames.size(), " frames, ", info_.cameras.size(), " cameras)");
  }

  SceneInfo info_;
  std::vector<FrameExtra> extra_;
  std::vector<std::vector<double>> distortion_;  // per camera
  PointCache cache_;
};

struct Datum {
  const json* value = nullptr;  // the datum entry of `data`
  std::string name;             // id.name as written
  std::string where;            // "data[i]"
};

// Checks that a file named by the scene exists (so that a broken download fails at open time).
void require_file(const std::string& scene_file, const std::string& field, const fs::path& path) {
  std::error_code ec;
  TRIG_CHECK(fs::is_regular_file(path, ec), scene_file, field, "names '", path.string(), "', which does not exist");
}

}  // namespace

Options parse_options(const ReaderOptions& o) {
  Options out;
  static const std::set<std::string> kKnown{"cameras", "frame_step", "lidar", "missing_cameras"};
  for (const auto& [key, value] : o.extra) {
    if (kKnown.count(key) == 0) {
      TRIG_FAIL(o.root, "extra." + key, "unknown option for the ddad reader (known: cameras, frame_step, lidar, missing_cameras)");
    }
  }
  if (const auto it = o.extra.find("cameras"); it != o.extra.end()) {
    out.cameras = split_list(it->second);
    TRIG_CHECK(!out.cameras.empty(), o.root, "extra.cameras", "must list at least one camera");
    std::set<std::string> seen;
    for (const auto& c : out.cameras) {
      TRIG_CHECK(seen.insert(upper(c)).second, o.root, "extra.cameras", "camera '", c, "' is listed twice");
    }
  }
  if (const auto it = o.extra.find("frame_step"); it != o.extra.end()) {
    TRIG_CHECK(parse_positive_int(it->second, out.frame_step), o.root, "extra.frame_step", "must be a positive integer, got '",
               it->second, "'");
  }
  if (const auto it = o.extra.find("lidar"); it != o.extra.end()) {
    out.lidar = trim(it->second);
    TRIG_CHECK(!out.lidar.empty(), o.root, "extra.lidar", "must not be empty");
  }
  if (const auto it = o.extra.find("missing_cameras"); it != o.extra.end()) {
    TRIG_CHECK(it->second == "error" || it->second == "skip_scene", o.root, "extra.missing_cameras",
               "must be 'error' or 'skip_scene', got '", it->second, "'");
    out.skip_incomplete_scenes = it->second == "skip_scene";
  }
  return out;
}

ScenePtr open_scene(const fs::path& scene_json, const Options& options, const std::string& scene_id) {
  TORCH_CHECK(options.frame_step >= 1 && !options.cameras.empty(), "ddad::open_scene: bad options");
  const Json j{scene_json.string()};
  const fs::path dir = scene_json.parent_path();
  const json root = j.parse(scene_json);
  TRIG_CHECK(root.is_object(), j.file, "", "expected a JSON object, got ", kind_of(root));
  const auto& samples = j.array(root, "samples", "");
  const auto& data = j.array(root, "data", "");
  TRIG_CHECK(!samples.empty(), j.file, "samples", "the scene has no samples");

  std::map<std::string, Datum> by_key;
  for (size_t i = 0; i < data.size(); ++i) {
    const std::string where = "data[" + std::to_string(i) + "]";
    const auto& d = data[i];
    TRIG_CHECK(d.is_object(), j.file, where, "expected an object, got ", kind_of(d));
    Datum datum{&d, j.string(j.object(d, "id", where), "name", where + ".id"), where};
    const std::string key = j.string(d, "key", where);
    TRIG_CHECK(by_key.emplace(key, datum).second, j.file, where + ".key", "duplicate datum key '", key, "'");
  }

  SceneInfo info;
  info.dataset = "ddad";
  info.scene = scene_id.empty() ? dir.filename().string() : scene_id;
  std::vector<FrameExtra> extras;
  std::vector<std::vector<double>> distortion(options.cameras.size());
  std::map<std::string, Calibration> calibrations;
  std::string first_calibration;
  const std::string lidar_name = upper(options.lidar);
  int64_t last_timestamp = std::numeric_limits<int64_t>::min();

  for (size_t s = 0; s < samples.size(); s += static_cast<size_t>(options.frame_step)) {
    const std::string sw = "samples[" + std::to_string(s) + "]";
    const auto& sample = samples[s];
    TRIG_CHECK(sample.is_object(), j.file, sw, "expected an object, got ", kind_of(sample));
    const int64_t timestamp = parse_timestamp_us(j.string(j.object(sample, "id", sw), "timestamp", sw + ".id"), j.file,
                                                 sw + ".id.timestamp");
    TRIG_CHECK(timestamp > last_timestamp, j.file, sw + ".id.timestamp", "samples are not in increasing time order");
    last_timestamp = timestamp;
    const std::string calib_key = j.string(sample, "calibration_key", sw);
    if (calibrations.count(calib_key) == 0) {
      calibrations.emplace(calib_key, read_calibration(dir / "calibration" / (calib_key + ".json")));
    }
    const Calibration& calib = calibrations.at(calib_key);
    const std::string calib_file = (dir / "calibration" / (calib_key + ".json")).string();
    if (first_calibration.empty()) first_calibration = calib_key;

    // The sample's datums by upper-case name.
    std::map<std::string, const Datum*> datums;
    const auto& keys = j.array(sample, "datum_keys", sw);
    for (size_t k = 0; k < keys.size(); ++k) {
      const std::string field = sw + ".datum_keys[" + std::to_string(k) + "]";
      const std::string key = j.string_value(keys[k], field);
      const auto it = by_key.find(key);
      TRIG_CHECK(it != by_key.end(), j.file, field, "datum key '", key, "' is not in the scene's data");
      datums[upper(it->second.name)] = &it->second;
    }
    std::vector<std::string> missing;
    for (const auto& cam : options.cameras) {
      if (datums.count(upper(cam)) == 0) missing.push_back(cam);
    }
    if (!missing.empty()) {
      if (options.skip_incomplete_scenes) {
        spdlog::warn("ddad: skipping scene {} ({}): {} has no datum for camera {}", info.scene, j.file, sw, missing.front());
        return nullptr;
      }
      std::string present;
      for (const auto& [name, d] : datums) present += (present.empty() ? "" : ", ") + d->name;
      TRIG_FAIL(j.file, sw + ".datum_keys", "no datum for camera ", missing.front(), " (the sample has ", present,
                "); configure extra.cameras to a subset or set missing_cameras: skip_scene");
    }

    FrameInfo frame;
    frame.timestamp_us = timestamp;
    FrameExtra fx;
    for (size_t c = 0; c < options.cameras.size(); ++c) {
      const std::string& name = options.cameras[c];
      const Datum& d = *datums.at(upper(name));
      const std::string dw = d.where + ".datum";
      const auto& body = j.object(*d.value, "datum", d.where);
      TRIG_CHECK(body.contains("image"), j.file, dw, "datum of ", name, " is not an image");
      const auto& im = j.object(body, "image", dw);
      const std::string iw = dw + ".image";
      const fs::path file = dir / j.string(im, "filename", iw);
      require_file(j.file, iw + ".filename", file);
      const int64_t width = j.integer(im, "width", iw), height = j.integer(im, "height", iw);
      io::check_image_size(width, height, j.file, iw);
      ViewExtra view;
      view.world_from_cam = j.pose(im, "pose", iw);
      const auto cal = calib.sensors.find(upper(name));
      TRIG_CHECK(cal != calib.sensors.end(), calib_file, "names", "no calibration for camera ", name);
      TRIG_CHECK(cal->second.is_camera, calib_file, "intrinsics", "sensor ", name, " has no camera intrinsics");
      if (extras.empty()) {
        CameraInfo ci;
        ci.name = name;
        ci.width = width;
        ci.height = height;
        ci.K = cal->second.K;
        ci.ego_from_cam = cal->second.ego_from_sensor;
        info.cameras.push_back(ci);
        distortion[c] = cal->second.distortion;
      } else {
        const CameraInfo& ci = info.cameras[c];
        TRIG_CHECK(ci.width == width && ci.height == height, j.file, iw, "image size ", width, "x", height, " of ", name,
                   " differs from the scene's first frame (", ci.width, "x", ci.height, ")");
        TRIG_CHECK(ci.K.isApprox(cal->second.K, 1e-9) && ci.ego_from_cam.isApprox(cal->second.ego_from_sensor, 1e-9) &&
                       distortion[c] == cal->second.distortion,
                   calib_file, "", "calibration of ", name, " differs from calibration ", first_calibration,
                   " used by the scene's first frame (a moving rig is not supported)");
      }
      frame.images.push_back(file.string());
      fx.views.push_back(view);
    }
    // LiDAR: depth source and ego pose.
    const auto lidar = datums.find(lidar_name);
    if (lidar != datums.end()) {
      const Datum& d = *lidar->second;
      const std::string dw = d.where + ".datum";
      const auto& body = j.object(*d.value, "datum", d.where);
      TRIG_CHECK(body.contains("point_cloud"), j.file, dw, "datum of ", d.name, " is not a point cloud");
      const auto& pc = j.object(body, "point_cloud", dw);
      const std::string pw = dw + ".point_cloud";
      const fs::path file = dir / j.string(pc, "filename", pw);
      TRIG_CHECK(file.extension() == ".npz", j.file, pw + ".filename", "only .npz point clouds are supported, got '",
                 file.filename().string(), "'");
      require_file(j.file, pw + ".filename", file);
      if (pc.contains("point_format")) {
        const auto& format = j.array(pc, "point_format", pw);
        TRIG_CHECK(format.size() >= 3 && format[0] == "X" && format[1] == "Y" && format[2] == "Z", j.file,
                   pw + ".point_format", "must start with X, Y, Z, got ", format.dump());
      }
      fx.lidar = file.string();
      fx.world_from_lidar = j.pose(pc, "pose", pw);
      const auto cal = calib.sensors.find(lidar_name);
      TRIG_CHECK(cal != calib.sensors.end(), calib_file, "names", "no calibration for ", d.name);
      frame.world_from_ego = fx.world_from_lidar * geometry::invert_rigid(cal->second.ego_from_sensor);
      frame.depth.assign(options.cameras.size(), fx.lidar);
    } else {
      frame.world_from_ego = fx.views[0].world_from_cam * geometry::invert_rigid(info.cameras[0].ego_from_cam);
    }
    TRIG_CHECK(geometry::is_rigid(frame.world_from_ego), j.file, sw, "the ego pose is not a rigid transform");
    info.frames.push_back(std::move(frame));
    extras.push_back(std::move(fx));
  }
  return std::make_shared<DdadScene>(std::move(info), std::move(extras), std::move(distortion));
}

std::vector<ScenePtr> open_dataset(const ReaderOptions& o) {
  const Options options = parse_options(o);
  TRIG_CHECK(!o.root.empty(), "", "root", "the ddad reader needs a root (the folder of the scene-dataset JSON, or that file)");
  fs::path dataset_json = o.root;
  std::error_code ec;
  if (fs::is_directory(dataset_json, ec)) {
    if (fs::is_regular_file(dataset_json / "ddad.json", ec)) {
      dataset_json /= "ddad.json";
    } else {
      std::vector<fs::path> candidates, named;
      for (const auto& e : fs::directory_iterator(dataset_json, ec)) {
        if (!e.is_regular_file() || e.path().extension() != ".json") continue;
        candidates.push_back(e.path());
        if (e.path().filename().string().rfind("scene_dataset", 0) == 0) named.push_back(e.path());
      }
      const auto& pick = named.empty() ? candidates : named;
      TRIG_CHECK(pick.size() == 1, o.root, "root",
                 pick.empty() ? std::string("no ddad.json or scene_dataset*.json in this folder")
                              : "several scene-dataset JSON candidates; give the file itself as root");
      dataset_json = pick.front();
    }
  }
  TRIG_CHECK(fs::is_regular_file(dataset_json, ec), dataset_json.string(), "", "file not found");
  const Json j{dataset_json.string()};
  const json root = j.parse(dataset_json);
  TRIG_CHECK(root.is_object(), j.file, "", "expected a JSON object, got ", kind_of(root));
  const auto& splits = j.object(root, "scene_splits", "");

  static const std::map<std::string, std::string> kSplitIds{{"train", "0"}, {"val", "1"}, {"validation", "1"}, {"test", "2"},
                                                             {"train_overfit", "3"}};
  std::vector<std::string> split_ids;
  std::vector<std::string> wanted;  // scene folder names from a list file
  if (o.split.empty()) {
    for (const auto& [k, v] : splits.items()) split_ids.push_back(k);
    std::sort(split_ids.begin(), split_ids.end());
  } else if (kSplitIds.count(o.split) || (o.split.size() == 1 && o.split[0] >= '0' && o.split[0] <= '3')) {
    split_ids.push_back(kSplitIds.count(o.split) ? kSplitIds.at(o.split) : o.split);
    TRIG_CHECK(splits.contains(split_ids[0]), j.file, "scene_splits", "has no split ", split_ids[0], " ('", o.split, "')");
  } else {
    TRIG_CHECK(fs::is_regular_file(o.split, ec), o.split, "split",
               "is neither a split name (train, val, test, train_overfit, 0-3) nor a list file");
    wanted = reader_support::read_scene_list(o.split);  // strict: names the file and line
    for (const auto& [k, v] : splits.items()) split_ids.push_back(k);
    std::sort(split_ids.begin(), split_ids.end());
  }

  std::vector<std::string> files;
  std::set<std::string> seen;
  for (const auto& id : split_ids) {
    const std::string sw = "scene_splits." + id;
    const auto& names = j.array(j.object(splits, id, "scene_splits"), "filenames", sw);
    for (size_t i = 0; i < names.size(); ++i) {
      const std::string f = j.string_value(names[i], sw + ".filenames[" + std::to_string(i) + "]");
      if (seen.insert(f).second) files.push_back(f);
    }
  }
  if (!wanted.empty()) {
    std::map<std::string, std::string> by_folder;
    for (const auto& f : files) by_folder[fs::path(f).parent_path().filename().string()] = f;
    files.clear();
    for (const auto& w : wanted) {
      const auto it = by_folder.find(w);
      TRIG_CHECK(it != by_folder.end(), o.split, "", "scene '", w, "' is not in ", j.file);
      files.push_back(it->second);
    }
  }

  std::vector<ScenePtr> scenes;
  int64_t skipped = 0;
  for (const auto& f : files) {
    if (o.max_scenes > 0 && static_cast<int64_t>(scenes.size()) >= o.max_scenes) break;
    const fs::path path = dataset_json.parent_path() / f;
    auto scene = open_scene(path, options, fs::path(f).parent_path().filename().string());
    if (scene) {
      scenes.push_back(std::move(scene));
    } else {
      ++skipped;
    }
  }
  if (skipped > 0) spdlog::warn("ddad: skipped {} of {} scenes that lack a configured camera", skipped, skipped + scenes.size());
  TRIG_CHECK(!scenes.empty(), j.file, "scene_splits", "no scenes to read (split '", o.split, "')");
  return scenes;
}

}  // namespace ddad

void register_ddad_reader() { register_reader("ddad", ddad::open_dataset); }

}  // namespace trig::data
