#include "trig/data/datasets/openscene.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <list>
#include <mutex>
#include <sstream>
#include <unordered_map>

#include "trig/core/error.h"
#include "trig/core/profiling.h"
#include "trig/core/utf8.h"
#include "trig/data/datasets/reader_support.h"
#include "trig/data/lidar.h"
#include "trig/geometry/transform.h"
#include "trig/io/file.h"
#include "trig/io/image.h"
#include "trig/io/image_decode.h"
#include "trig/io/resample.h"

namespace fs = std::filesystem;
using trig::io::PickleValue;

namespace trig::data {

const std::vector<std::string>& openscene_camera_names() {
  static const std::vector<std::string> names = {"CAM_F0", "CAM_B0", "CAM_L0", "CAM_L1",
                                                 "CAM_L2", "CAM_R0", "CAM_R1", "CAM_R2"};
  return names;
}

// ---- numpy -------------------------------------------------------------------------------------
namespace {

using K = PickleValue::Kind;

std::string kind_name(const PickleValue& v) { return v.type_name(); }

// UTF-8 text -> one byte per code point (each < 256): what _codecs.encode(text, 'latin1') returns.
PickleValue latin1_encode(const PickleValue&, const PickleValue& args, const PickleValue&) {
  const auto& a = args.as_tuple();
  if (a.size() != 2 || !a[0].is(K::String) || !a[1].is(K::String)) {
    TRIG_FAIL("", "", "_codecs.encode expects (str, encoding)");
  }
  const std::string& enc = a[1].as_string();
  if (enc != "latin1" && enc != "latin-1" && enc != "iso-8859-1") {
    TRIG_FAIL("", "", "_codecs.encode: only latin1 is supported, got '", enc, "'");
  }
  const std::string& s = a[0].as_string();
  std::string out;
  out.reserve(s.size());
  for (size_t i = 0; i < s.size();) {
    // Python raises UnicodeEncodeError for a code point above U+00FF; so does this.
    const utf8::Step step = utf8::decode(s, i);
    if (step.error || step.code_point > 0xFF) {
      TRIG_FAIL("", "", "_codecs.encode: a character beyond latin-1 (byte ", static_cast<int>(static_cast<unsigned char>(s[i])),
                " at ", i, ")");
    }
    const uint32_t cp = step.code_point;
    i += step.length;
    out.push_back(static_cast<char>(cp));
  }
  return PickleValue::bytes(std::move(out));
}

struct Dtype {
  char kind = 0;      // f i u b U S O
  int64_t size = 0;   // bytes per element
  bool big = false;
  std::string name;   // e.g. "f8"
};

[[noreturn]] void fail_at(const std::string& file, const std::string& field, const std::string& why) {
  throw Error(file, field, why);
}

Dtype parse_dtype(const PickleValue& v, const std::string& file, const std::string& field) {
  if (!v.is(K::Object) || v.global_name() != "dtype") {
    fail_at(file, field, "expected a numpy dtype, got " + kind_name(v));
  }
  const auto& args = v.object_args();
  if (args.empty() || !args[0].is(K::String)) fail_at(file, field, "numpy dtype without a type string");
  std::string descr = args[0].as_string();
  Dtype d;
  if (!descr.empty() && (descr[0] == '<' || descr[0] == '>' || descr[0] == '|' || descr[0] == '=')) {
    d.big = descr[0] == '>';
    descr = descr.substr(1);
  }
  const auto& st = v.state();
  if (st.is(K::Tuple) && st.as_tuple().size() >= 2 && st.as_tuple()[1].is(K::String)) {
    d.big = st.as_tuple()[1].as_string() == ">";
  }
  if (descr.empty()) fail_at(file, field, "empty numpy dtype");
  d.kind = descr[0];
  const std::string digits = descr.substr(1);
  int64_t n = 0;
  // Sizes are 1–8 bytes for numbers and string widths stay far below 10^6 characters; more digits
  // would overflow the sum.
  if (digits.size() > 6) fail_at(file, field, "numpy dtype '" + descr + "': item size has more than 6 digits");
  for (char c : digits) {
    if (c < '0' || c > '9') fail_at(file, field, "unsupported numpy dtype '" + args[0].as_string() + "'");
    n = n * 10 + (c - '0');
  }
  switch (d.kind) {
    case 'f':
      if (n != 2 && n != 4 && n != 8) fail_at(file, field, "unsupported float size in dtype '" + descr + "'");
      d.size = n;
      break;
    case 'i':
    case 'u':
      if (n != 1 && n != 2 && n != 4 && n != 8) fail_at(file, field, "unsupported integer size in dtype '" + descr + "'");
      d.size = n;
      break;
    case 'b':
      d.size = 1;
      break;
    case 'U':
      d.size = 4 * n;
      break;
    case 'S':
      d.size = n;
      break;
    case 'O':
      d.size = 8;
      break;
    default:
      fail_at(file, field, "unsupported numpy dtype '" + descr + "'");
  }
  d.name = std::string(1, d.kind) + (d.kind == 'O' ? "" : std::to_string(d.kind == 'U' ? n : d.size));
  return d;
}

std::vector<int64_t> parse_shape(const PickleValue& v, const std::string& file, const std::string& field) {
  if (!v.is(K::Tuple) && !v.is(K::List)) fail_at(file, field, "numpy shape must be a tuple, got " + kind_name(v));
  std::vector<int64_t> shape;
  int64_t numel = 1;
  for (const auto& s : v.as_sequence()) {
    if (!s.is(K::Int) || s.as_int() < 0) fail_at(file, field, "numpy shape entries must be non-negative integers");
    shape.push_back(s.as_int());
    // Guards the element count (and its byte size) against overflow on hostile input.
    if (s.as_int() > 0 && numel > (int64_t(1) << 40) / s.as_int()) fail_at(file, field, "implausibly large numpy shape");
    numel *= s.as_int();
  }
  return shape;
}

double half_to_double(uint16_t h) {
  const int sign = h >> 15, exp = (h >> 10) & 0x1F, frac = h & 0x3FF;
  double v = exp == 0 ? std::ldexp(frac, -24) : exp == 31 ? (frac ? NAN : INFINITY) : std::ldexp(frac + 1024, exp - 25);
  return sign ? -v : v;
}

// Decodes raw element bytes into `out` (numeric) or `strings`.
void decode_bytes(const std::string& raw, const Dtype& d, int64_t n, NumpyArray& out, const std::string& file,
                  const std::string& field) {
  // n · size from the file can wrap int64: compared by division first.
  if (n < 0 || d.size <= 0 || (n > 0 && d.size > std::numeric_limits<int64_t>::max() / n)) {
    std::ostringstream os;
    os << "numpy data: " << n << " elements of " << d.name << " overflow a byte count";
    fail_at(file, field, os.str());
  }
  const int64_t need = n * d.size;
  if (static_cast<int64_t>(raw.size()) != need) {
    std::ostringstream os;
    os << "numpy data has " << raw.size() << " bytes, but " << n << " elements of " << d.name << " need " << need;
    fail_at(file, field, os.str());
  }
  const auto* p = reinterpret_cast<const unsigned char*>(raw.data());
  if (d.kind == 'U' || d.kind == 'S') {
    for (int64_t i = 0; i < n; ++i) {
      std::string s;
      if (d.kind == 'S') {
        s.assign(reinterpret_cast<const char*>(p + i * d.size), static_cast<size_t>(d.size));
      } else {
        for (int64_t k = 0; k < d.size / 4; ++k) {
          const unsigned char* q = p + i * d.size + 4 * k;
          const uint32_t cp = d.big ? (uint32_t(q[0]) << 24 | uint32_t(q[1]) << 16 | uint32_t(q[2]) << 8 | q[3])
                                    : (uint32_t(q[3]) << 24 | uint32_t(q[2]) << 16 | uint32_t(q[1]) << 8 | q[0]);
          if (cp < 0x80) {
            s.push_back(static_cast<char>(cp));
          } else if (cp < 0x800) {
            s.push_back(static_cast<char>(0xC0 | (cp >> 6)));
            s.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
          } else if (cp < 0x10000) {
            s.push_back(static_cast<char>(0xE0 | (cp >> 12)));
            s.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
            s.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
          } else {
            s.push_back(static_cast<char>(0xF0 | (cp >> 18)));
            s.push_back(static_cast<char>(0x80 | ((cp >> 12) & 0x3F)));
            s.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
            s.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
          }
        }
      }
      while (!s.empty() && s.back() == '\0') s.pop_back();
      out.strings.push_back(std::move(s));
    }
    return;
  }
  out.values.resize(static_cast<size_t>(n));
  unsigned char buf[8];
  for (int64_t i = 0; i < n; ++i) {
    const unsigned char* q = p + i * d.size;
    for (int64_t k = 0; k < d.size; ++k) buf[k] = d.big ? q[d.size - 1 - k] : q[k];  // -> little endian
    double v = 0;
    switch (d.kind) {
      case 'f':
        if (d.size == 8) {
          double x;
          std::memcpy(&x, buf, 8);
          v = x;
        } else if (d.size == 4) {
          float x;
          std::memcpy(&x, buf, 4);
          v = x;
        } else {
          v = half_to_double(static_cast<uint16_t>(buf[0] | buf[1] << 8));
        }
        break;
      case 'b': v = buf[0] != 0; break;
      case 'u': {
        uint64_t x = 0;
        for (int64_t k = 0; k < d.size; ++k) x |= uint64_t(buf[k]) << (8 * k);
        v = static_cast<double>(x);
        break;
      }
      case 'i': {
        uint64_t x = 0;
        for (int64_t k = 0; k < d.size; ++k) x |= uint64_t(buf[k]) << (8 * k);
        if (d.size < 8 && (x >> (8 * d.size - 1)) & 1) x |= ~uint64_t(0) << (8 * d.size);  // sign-extend
        int64_t s;
        std::memcpy(&s, &x, 8);
        v = static_cast<double>(s);
        break;
      }
      default: fail_at(file, field, "cannot decode dtype " + d.name);
    }
    out.values[static_cast<size_t>(i)] = v;
  }
}

// Fortran (column-major) order -> C order.
template <class T>
void fortran_to_c(std::vector<T>& v, const std::vector<int64_t>& shape) {
  if (shape.size() < 2 || v.empty()) return;
  const size_t nd = shape.size();
  std::vector<T> out(v.size());
  std::vector<int64_t> idx(nd, 0);
  for (size_t c = 0; c < v.size(); ++c) {
    // idx is the multi-index of C-order position c; its Fortran offset:
    int64_t f = 0, stride = 1;
    for (size_t k = 0; k < nd; ++k) {
      f += idx[k] * stride;
      stride *= shape[k];
    }
    out[c] = v[static_cast<size_t>(f)];
    for (size_t k = nd; k-- > 0;) {
      if (++idx[k] < shape[k]) break;
      idx[k] = 0;
    }
  }
  v.swap(out);
}

int64_t numel_of(const std::vector<int64_t>& shape) {
  int64_t n = 1;
  for (auto s : shape) n *= s;
  return n;
}

void flatten_numbers(const PickleValue& v, NumpyArray& out, std::vector<int64_t>& shape, size_t depth,
                     const std::string& file, const std::string& field) {
  if (v.is(K::List) || v.is(K::Tuple)) {
    const auto& items = v.as_sequence();
    if (depth == shape.size()) {
      if (depth > 0 && out.numel() > 0 && !out.values.empty()) fail_at(file, field, "ragged nested list");
      shape.push_back(static_cast<int64_t>(items.size()));
    } else if (shape[depth] != static_cast<int64_t>(items.size())) {
      fail_at(file, field, "ragged nested list (rows of different lengths)");
    }
    for (const auto& item : items) flatten_numbers(item, out, shape, depth + 1, file, field);
    return;
  }
  if (depth != shape.size()) fail_at(file, field, "ragged nested list (a number where a list was expected)");
  if (v.is(K::Int) || v.is(K::Bool)) {
    out.values.push_back(static_cast<double>(v.as_int()));
  } else if (v.is(K::Float)) {
    out.values.push_back(v.as_float());
  } else {
    fail_at(file, field, "expected numbers, got " + kind_name(v));
  }
}

}  // namespace

int64_t NumpyArray::numel() const { return numel_of(shape); }

io::UnpickleOptions numpy_unpickle_options() {
  io::UnpickleOptions o;
  for (const char* core : {"numpy.core", "numpy._core"}) {
    o.globals[std::string(core) + ".multiarray._reconstruct"] = io::object_handler();
    o.globals[std::string(core) + ".numeric._frombuffer"] = io::object_handler();
    o.globals[std::string(core) + ".multiarray.scalar"] = io::object_handler();
  }
  o.globals["numpy.ndarray"] = io::GlobalHandler();  // passed to _reconstruct, never called
  o.globals["numpy.dtype"] = io::object_handler();
  o.globals["_codecs.encode"] = latin1_encode;
  return o;
}

PickleValue read_numpy_pickle(const fs::path& path) {
  std::error_code ec;
  TRIG_CHECK(fs::is_regular_file(path, ec), path.string(), "", "pickle not found");
  const io::MappedFile map(path);
  return io::unpickle(map.data(), map.size(), numpy_unpickle_options(), path.string());
}

NumpyArray to_numpy_array(const PickleValue& v, const std::string& file, const std::string& field) {
  NumpyArray out;
  if (v.is(K::Int) || v.is(K::Bool) || v.is(K::Float)) {
    out.dtype = v.is(K::Float) ? "f8" : "i8";
    out.values.push_back(v.is(K::Float) ? v.as_float() : static_cast<double>(v.as_int()));
    return out;
  }
  if (v.is(K::List) || v.is(K::Tuple)) {
    out.dtype = "f8";
    flatten_numbers(v, out, out.shape, 0, file, field);
    if (out.values.size() != static_cast<size_t>(out.numel())) fail_at(file, field, "ragged nested list");
    return out;
  }
  if (!v.is(K::Object)) fail_at(file, field, "expected a numpy array, got " + kind_name(v));
  const std::string name = v.global_name();
  const auto& args = v.object_args();
  std::string raw;
  bool fortran = false;
  Dtype d;
  const PickleValue* object_items = nullptr;
  if (name == "_reconstruct") {
    const auto& st = v.state();
    if (!st.is(K::Tuple) || st.as_tuple().size() != 5) {
      fail_at(file, field, "numpy array without its (version, shape, dtype, is_fortran, data) state");
    }
    const auto& s = st.as_tuple();
    out.shape = parse_shape(s[1], file, field);
    d = parse_dtype(s[2], file, field);
    if (!s[3].is(K::Bool) && !s[3].is(K::Int)) fail_at(file, field, "numpy is_fortran flag is " + kind_name(s[3]));
    fortran = s[3].as_int() != 0;
    if (s[4].is(K::Bytes) || s[4].is(K::String)) {
      raw = s[4].is(K::Bytes) ? s[4].as_bytes() : s[4].as_string();
    } else if (s[4].is(K::List)) {
      object_items = &s[4];
    } else {
      fail_at(file, field, "numpy array data is " + kind_name(s[4]));
    }
  } else if (name == "_frombuffer") {
    if (args.size() != 4 || !args[0].is(K::Bytes) || !args[3].is(K::String)) {
      fail_at(file, field, "numpy _frombuffer expects (bytes, dtype, shape, order)");
    }
    raw = args[0].as_bytes();
    d = parse_dtype(args[1], file, field);
    out.shape = parse_shape(args[2], file, field);
    fortran = args[3].as_string() == "F";
  } else if (name == "scalar") {
    if (args.size() != 2 || !args[1].is(K::Bytes)) fail_at(file, field, "numpy scalar expects (dtype, bytes)");
    d = parse_dtype(args[0], file, field);
    raw = args[1].as_bytes();
  } else {
    fail_at(file, field, "expected a numpy array, got " + kind_name(v));
  }
  out.dtype = d.name;
  const int64_t n = out.numel();
  if (object_items != nullptr || d.kind == 'O') {
    if (object_items == nullptr) fail_at(file, field, "object array without a list of items");
    const auto& items = object_items->as_list();
    if (static_cast<int64_t>(items.size()) != n) fail_at(file, field, "object array item count does not match its shape");
    for (const auto& it : items) {
      if (it.is(K::String)) {
        out.strings.push_back(it.as_string());
      } else if (it.is(K::Int) || it.is(K::Bool) || it.is(K::Float)) {
        out.values.push_back(it.is(K::Float) ? it.as_float() : static_cast<double>(it.as_int()));
      } else {
        fail_at(file, field, "object array item of type " + kind_name(it));
      }
    }
    if (!out.strings.empty() && !out.values.empty()) fail_at(file, field, "object array mixes strings and numbers");
  } else {
    decode_bytes(raw, d, n, out, file, field);
  }
  if (fortran) {
    fortran_to_c(out.values, out.shape);
    fortran_to_c(out.strings, out.shape);
  }
  return out;
}

Eigen::MatrixXd to_matrix(const PickleValue& v, const std::string& file, const std::string& field, int64_t rows,
                          int64_t cols) {
  const NumpyArray a = to_numpy_array(v, file, field);
  const bool shape_ok = cols == 1 ? (a.shape == std::vector<int64_t>{rows} || a.shape == std::vector<int64_t>{rows, 1})
                                  : a.shape == std::vector<int64_t>{rows, cols};
  if (!shape_ok || !a.strings.empty() || static_cast<int64_t>(a.values.size()) != rows * cols) {
    std::string shape = "(";
    for (size_t i = 0; i < a.shape.size(); ++i) shape += (i ? ", " : "") + std::to_string(a.shape[i]);
    shape += a.shape.size() == 1 ? ",)" : ")";
    fail_at(file, field,
            "expected a numeric array of shape (" + std::to_string(rows) + (cols == 1 ? ",)" : ", " + std::to_string(cols) + ")") +
                ", got shape " + shape + " of " + a.dtype);
  }
  Eigen::MatrixXd m(rows, cols);
  for (int64_t i = 0; i < rows * cols; ++i) {
    const double x = a.values[static_cast<size_t>(i)];
    if (!std::isfinite(x)) fail_at(file, field, "contains a non-finite number");
    m(i / cols, i % cols) = x;
  }
  return m;
}

// ---- .pcd ------------------------------------------------------------------------------------------

at::Tensor PointCloud::xyz(const std::string& file) const {
  std::vector<int64_t> cols;
  for (const char* name : {"x", "y", "z"}) {
    const auto it = std::find(fields.begin(), fields.end(), name);
    TRIG_CHECK(it != fields.end(), file, "FIELDS", "the point cloud has no '", name, "' field");
    cols.push_back(it - fields.begin());
  }
  return data.index_select(1, at::tensor(cols, at::kLong));
}

// Header limits of read_pcd (docs/reliability.md): fields per point and the COUNT of one field.
constexpr size_t kMaxPcdFields = 256;
constexpr int64_t kMaxPcdCount = 4096;

PointCloud read_pcd(const fs::path& path) {
  const std::string file = path.string();
  const io::MappedFile map(path);
  const char* p = reinterpret_cast<const char*>(map.data());
  const size_t size = map.size();
  size_t pos = 0;
  std::vector<std::string> fields, types;
  std::vector<int64_t> sizes, counts;
  int64_t width = -1, height = -1, points = -1;
  std::string data_kind;
  bool have_count = false;
  const auto numbers = [&](std::istringstream& in, const std::string& key) {
    std::vector<int64_t> v;
    std::string tok;
    while (in >> tok) {
      char* end = nullptr;
      const long long x = std::strtoll(tok.c_str(), &end, 10);
      TRIG_CHECK(*end == '\0' && x >= 0, file, key, "'", tok, "' is not a non-negative integer");
      v.push_back(x);
    }
    return v;
  };
  while (data_kind.empty()) {
    TRIG_CHECK(pos < size, file, "header", "ends before its DATA line (truncated or not a .pcd file)");
    const void* nl = std::memchr(p + pos, '\n', size - pos);
    TRIG_CHECK(nl != nullptr, file, "header", "ends before its DATA line (truncated or not a .pcd file)");
    const size_t end = static_cast<const char*>(nl) - p;
    std::string line(p + pos, end - pos);
    pos = end + 1;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    std::istringstream in(line);
    std::string key;
    in >> key;
    if (key == "VERSION") {
      std::string v;
      in >> v;
      TRIG_CHECK(v == "0.7" || v == ".7" || v == "0.6" || v == ".6", file, "VERSION", "unsupported PCD version '", v, "'");
    } else if (key == "FIELDS") {
      for (std::string f; in >> f;) fields.push_back(f);
    } else if (key == "SIZE") {
      sizes = numbers(in, key);
    } else if (key == "TYPE") {
      for (std::string t; in >> t;) types.push_back(t);
    } else if (key == "COUNT") {
      counts = numbers(in, key);
      have_count = true;
    } else if (key == "WIDTH" || key == "HEIGHT" || key == "POINTS") {
      const auto v = numbers(in, key);
      TRIG_CHECK(v.size() == 1, file, key, "expected one integer");
      (key == "WIDTH" ? width : key == "HEIGHT" ? height : points) = v[0];
    } else if (key == "VIEWPOINT") {
      std::vector<double> v;
      for (double x; in >> x;) v.push_back(x);
      TRIG_CHECK(v == std::vector<double>({0, 0, 0, 1, 0, 0, 0}), file, "VIEWPOINT",
                 "only the identity viewpoint (0 0 0 1 0 0 0) is supported");
    } else if (key == "DATA") {
      in >> data_kind;
      TRIG_CHECK(!data_kind.empty(), file, "DATA", "missing the data format");
    } else {
      TRIG_FAIL(file, "header", "unknown PCD header line '", line.substr(0, 40), "'");
    }
  }
  TRIG_CHECK(!fields.empty(), file, "FIELDS", "required header line is missing");
  TRIG_CHECK(fields.size() <= kMaxPcdFields, file, "FIELDS", fields.size(), " fields, more than the ", kMaxPcdFields, " accepted");
  if (!have_count) counts.assign(fields.size(), 1);
  TRIG_CHECK(sizes.size() == fields.size() && types.size() == fields.size() && counts.size() == fields.size(), file,
             "SIZE", "FIELDS, SIZE, TYPE and COUNT must have one entry per field (", fields.size(), " fields, ",
             sizes.size(), " sizes, ", types.size(), " types, ", counts.size(), " counts)");
  TRIG_CHECK(width >= 0 && height >= 0, file, "WIDTH", "WIDTH and HEIGHT are required");
  TRIG_CHECK(width < (int64_t(1) << 31) && height < (int64_t(1) << 31), file, "WIDTH", "WIDTH or HEIGHT is implausibly large");
  if (points < 0) points = width * height;
  TRIG_CHECK(points == width * height, file, "POINTS", "POINTS ", points, " differs from WIDTH x HEIGHT = ", width, " x ",
             height);
  std::vector<std::string> names;
  int64_t record = 0;
  for (size_t f = 0; f < fields.size(); ++f) {
    const std::string& t = types[f];
    const int64_t s = sizes[f];
    const bool ok = (t == "F" && (s == 4 || s == 8)) || ((t == "I" || t == "U") && (s == 1 || s == 2 || s == 4 || s == 8));
    TRIG_CHECK(ok, file, "TYPE", "field '", fields[f], "' has unsupported type ", t, " of size ", s);
    TRIG_CHECK(counts[f] >= 1, file, "COUNT", "field '", fields[f], "' has count 0");
    // Real clouds have counts of 1 to a few dozen (a 33-bin histogram); each count becomes a column.
    TRIG_CHECK(counts[f] <= kMaxPcdCount, file, "COUNT", "field '", fields[f], "' has count ", counts[f], ", more than the ",
               kMaxPcdCount, " accepted");
    for (int64_t k = 0; k < counts[f]; ++k) names.push_back(counts[f] == 1 ? fields[f] : fields[f] + "_" + std::to_string(k));
    record += s * counts[f];
  }
  const int64_t columns = static_cast<int64_t>(names.size());
  const int64_t available = static_cast<int64_t>(size - pos);
  // Check the claimed size against the bytes present before allocating anything.
  if (data_kind == "binary") {
    TRIG_CHECK(points <= available / record, file, "POINTS", "the header says ", points, " points of ", record,
               " bytes but only ", available, " bytes of data follow (room for ", available / record,
               " points); truncated?");
  } else if (data_kind == "ascii") {
    // Each value takes at least a digit and a separator (the last one may lack its separator).
    TRIG_CHECK(points <= (available + 1) / (2 * columns), file, "POINTS", "the header says ", points, " points of ",
               columns, " values but only ", available, " bytes of data follow (room for ",
               (available + 1) / (2 * columns), " points); truncated?");
  }
  PointCloud cloud;
  cloud.fields = names;
  double* out = nullptr;
  if (data_kind == "binary" || data_kind == "ascii") {
    cloud.data = at::empty({points, columns}, at::kDouble);
    out = cloud.data.data_ptr<double>();
  }
  if (data_kind == "binary") {
    // One decoder per column, resolved once.
    struct Column {
      int64_t offset;
      int kind;  // 0 F4, 1 F8, 2 signed, 3 unsigned
      int64_t size;
    };
    std::vector<Column> cols;
    int64_t offset = 0;
    for (size_t f = 0; f < fields.size(); ++f) {
      for (int64_t k = 0; k < counts[f]; ++k, offset += sizes[f]) {
        const int kind = types[f] == "F" ? (sizes[f] == 4 ? 0 : 1) : types[f] == "I" ? 2 : 3;
        cols.push_back({offset, kind, sizes[f]});
      }
    }
    const auto* d = reinterpret_cast<const unsigned char*>(p + pos);
    for (int64_t i = 0; i < points; ++i) {
      const unsigned char* r = d + i * record;
      double* o = out + i * columns;
      for (int64_t col = 0; col < columns; ++col) {
        const Column& c = cols[static_cast<size_t>(col)];
        const unsigned char* q = r + c.offset;
        if (c.kind == 0) {
          float x;
          std::memcpy(&x, q, 4);
          o[col] = x;
        } else if (c.kind == 1) {
          std::memcpy(&o[col], q, 8);
        } else {
          uint64_t x = 0;
          std::memcpy(&x, q, static_cast<size_t>(c.size));
          if (c.kind == 2) {
            if (c.size < 8 && ((x >> (8 * c.size - 1)) & 1)) x |= ~uint64_t(0) << (8 * c.size);
            int64_t y;
            std::memcpy(&y, &x, 8);
            o[col] = static_cast<double>(y);
          } else {
            o[col] = static_cast<double>(x);
          }
        }
      }
    }
  } else if (data_kind == "ascii") {
    std::istringstream in(std::string(p + pos, size - pos));
    std::string line;
    int64_t i = 0;
    while (std::getline(in, line)) {
      if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
      TRIG_CHECK(i < points, file, "POINTS", "the header says ", points, " points but the data has more lines");
      std::istringstream ls(line);
      int64_t col = 0;
      for (std::string tok; ls >> tok; ++col) {
        TRIG_CHECK(col < columns, file, "point " + std::to_string(i), "has more than ", columns, " values");
        char* end = nullptr;
        const double v = std::strtod(tok.c_str(), &end);
        TRIG_CHECK(*end == '\0', file, "point " + std::to_string(i), "'", tok, "' is not a number");
        out[i * columns + col] = v;
      }
      TRIG_CHECK(col == columns, file, "point " + std::to_string(i), "has ", col, " values, expected ", columns);
      ++i;
    }
    TRIG_CHECK(i == points, file, "POINTS", "the header says ", points, " points but the data has ", i, " lines; truncated?");
  } else if (data_kind == "binary_compressed") {
    TRIG_FAIL(file, "DATA", "binary_compressed PCD files are not supported (convert to binary)");
  } else {
    TRIG_FAIL(file, "DATA", "unknown data format '", data_kind, "' (expected ascii or binary)");
  }
  return cloud;
}

// ---- undistortion ------------------------------------------------------------------------------

Eigen::Vector2d distort_normalized(const Eigen::Vector2d& xy, const Eigen::Matrix<double, 5, 1>& d) {
  const double x = xy.x(), y = xy.y(), r2 = x * x + y * y;
  const double radial = 1 + ((d[4] * r2 + d[1]) * r2 + d[0]) * r2;
  return {x * radial + 2 * d[2] * x * y + d[3] * (r2 + 2 * x * x), y * radial + d[2] * (r2 + 2 * y * y) + 2 * d[3] * x * y};
}

Eigen::Vector2d undistort_normalized(const Eigen::Vector2d& xy_distorted, const Eigen::Matrix<double, 5, 1>& d,
                                     int iterations) {
  const double x0 = xy_distorted.x(), y0 = xy_distorted.y();
  double x = x0, y = y0;
  for (int j = 0; j < iterations; ++j) {
    const double r2 = x * x + y * y;
    const double icdist = 1 / (1 + ((d[4] * r2 + d[1]) * r2 + d[0]) * r2);
    if (icdist < 0) return {x0, y0};
    const double dx = 2 * d[2] * x * y + d[3] * (r2 + 2 * x * x);
    const double dy = d[2] * (r2 + 2 * y * y) + 2 * d[3] * x * y;
    x = (x0 - dx) * icdist;
    y = (y0 - dy) * icdist;
  }
  return {x, y};
}

Undistortion make_undistortion(const Eigen::Matrix3d& K, const Eigen::Matrix<double, 5, 1>& distortion, int64_t width,
                               int64_t height, const std::string& mode) {
  TRIG_CHECK(mode == "crop" || mode == "keep_k" || mode == "none", "", "undistort", "must be crop, keep_k or none, got '",
             mode, "'");
  Undistortion u;
  u.K_in = u.K_out = K;
  u.distortion = distortion;
  u.in_width = u.out_width = width;
  u.in_height = u.out_height = height;
  u.identity = distortion.isZero(0.0);
  if (u.identity) return u;
  TRIG_CHECK(mode != "none", "", "undistort", "the distortion coefficients are not zero; use crop or keep_k");
  if (mode == "keep_k") return u;
  // cv::getOptimalNewCameraMatrix(K, D, size, alpha = 0): the largest rectangle inside the undistorted
  // image of a 9x9 grid over the distorted image, mapped onto the whole viewport.
  const int N = 9;
  const auto inner = [&](const Eigen::Matrix3d* P, double& x0, double& y0, double& x1, double& y1) {
    x0 = y0 = -std::numeric_limits<double>::max();
    x1 = y1 = std::numeric_limits<double>::max();
    for (int y = 0; y < N; ++y) {
      for (int x = 0; x < N; ++x) {
        const double pu = static_cast<double>(x) * width / (N - 1), pv = static_cast<double>(y) * height / (N - 1);
        Eigen::Vector2d n = undistort_normalized({(pu - K(0, 2)) / K(0, 0), (pv - K(1, 2)) / K(1, 1)}, distortion);
        if (P != nullptr) n = Eigen::Vector2d((*P)(0, 0) * n.x() + (*P)(0, 2), (*P)(1, 1) * n.y() + (*P)(1, 2));
        if (x == 0) x0 = std::max(x0, n.x());
        if (x == N - 1) x1 = std::min(x1, n.x());
        if (y == 0) y0 = std::max(y0, n.y());
        if (y == N - 1) y1 = std::min(y1, n.y());
      }
    }
  };
  double x0, y0, x1, y1;
  inner(nullptr, x0, y0, x1, y1);
  TRIG_CHECK(x1 > x0 && y1 > y0, "", "distortion", "the distortion coefficients fold the image (no valid region)");
  Eigen::Matrix3d P = Eigen::Matrix3d::Identity();
  P(0, 0) = (width - 1) / (x1 - x0);
  P(1, 1) = (height - 1) / (y1 - y0);
  P(0, 2) = -P(0, 0) * x0;
  P(1, 2) = -P(1, 1) * y0;
  // The valid-pixel ROI (cv::Rect of the inner rectangle in the new image, clipped to it).
  inner(&P, x0, y0, x1, y1);
  const int64_t rx = std::max<int64_t>(0, std::lround(x0)), ry = std::max<int64_t>(0, std::lround(y0));
  const int64_t rw = std::min<int64_t>(width - rx, std::lround(x1 - x0)), rh = std::min<int64_t>(height - ry, std::lround(y1 - y0));
  TRIG_CHECK(rw > 0 && rh > 0, "", "distortion", "empty valid region after undistortion");
  u.K_out = P;
  u.K_out(0, 2) -= static_cast<double>(rx);
  u.K_out(1, 2) -= static_cast<double>(ry);
  u.out_width = rw;
  u.out_height = rh;
  return u;
}

namespace {

struct RemapTables {
  cv::Mat map1, map2;
};

// A small LRU cache of remap tables, keyed by the exact calibration.
class RemapCache {
 public:
  std::shared_ptr<const RemapTables> get(const Undistortion& u) {
    std::string key(reinterpret_cast<const char*>(u.K_in.data()), sizeof(double) * 9);
    key.append(reinterpret_cast<const char*>(u.K_out.data()), sizeof(double) * 9);
    key.append(reinterpret_cast<const char*>(u.distortion.data()), sizeof(double) * 5);
    for (const int64_t v : {u.in_width, u.in_height, u.out_width, u.out_height}) key.append(reinterpret_cast<const char*>(&v), 8);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      const auto it = index_.find(key);
      if (it != index_.end()) {
        order_.splice(order_.begin(), order_, it->second);
        return it->second->second;
      }
    }
    auto tables = std::make_shared<RemapTables>();
    cv::Mat mx(static_cast<int>(u.out_height), static_cast<int>(u.out_width), CV_32FC1),
        my(static_cast<int>(u.out_height), static_cast<int>(u.out_width), CV_32FC1);
    const Eigen::Matrix3d& P = u.K_out;
    const Eigen::Matrix3d& K = u.K_in;
    for (int v = 0; v < mx.rows; ++v) {
      float* px = mx.ptr<float>(v);
      float* py = my.ptr<float>(v);
      for (int c = 0; c < mx.cols; ++c) {
        const Eigen::Vector2d d = distort_normalized({(c - P(0, 2)) / P(0, 0), (v - P(1, 2)) / P(1, 1)}, u.distortion);
        px[c] = static_cast<float>(K(0, 0) * d.x() + K(0, 1) * d.y() + K(0, 2));
        py[c] = static_cast<float>(K(1, 1) * d.y() + K(1, 2));
      }
    }
    cv::convertMaps(mx, my, tables->map1, tables->map2, CV_16SC2);
    std::lock_guard<std::mutex> lock(mutex_);
    order_.emplace_front(key, tables);
    index_[key] = order_.begin();
    while (order_.size() > kCapacity) {
      index_.erase(order_.back().first);
      order_.pop_back();
    }
    return tables;
  }

 private:
  static constexpr size_t kCapacity = 16;
  std::mutex mutex_;
  std::list<std::pair<std::string, std::shared_ptr<const RemapTables>>> order_;
  std::unordered_map<std::string, decltype(order_)::iterator> index_;
};

RemapCache& remap_cache() {
  static RemapCache cache;
  return cache;
}

}  // namespace

namespace {

// Decodes as io::read_image_rgb does (8/16-bit; grey, colour or colour+alpha), but remaps the
// integer RGB pixels before widening them to float (a third of the memory traffic of a float remap).
// With out_width/out_height > 0 the remapped pixels are resized to that size instead
// (io::resample_bicubic_aa, the model-input path).
at::Tensor read_undistorted_rgb(const fs::path& path, const Undistortion& u, int64_t out_width = 0, int64_t out_height = 0) {
  const std::string name = path.string();
  io::DecodeChecks checks;
  checks.width = u.in_width;
  checks.height = u.in_height;
  checks.size_source = "set the reader options image_width/image_height";
  checks.plain_pixels = true;
  const cv::Mat img = io::decode_image(io::read_file(path), name, cv::IMREAD_ANYDEPTH | cv::IMREAD_ANYCOLOR, checks);
  const auto tables = remap_cache().get(u);
  cv::Mat out;
  {
    StageTimer timer(Stage::kUndistort);
    cv::remap(img, out, tables->map1, tables->map2, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
  }
  const bool sixteen = out.depth() == CV_16U;
  if (out_width > 0) {
    io::PixelSource src;
    src.data = out.data;
    src.width = out.cols;
    src.height = out.rows;
    src.row_stride = static_cast<int64_t>(out.step1());
    src.channels = out.channels();
    src.bgr = true;
    src.sixteen = sixteen;
    return io::resample_bicubic_aa(src, out_height, out_width);
  }
  cv::Mat rgb;
  switch (out.channels()) {
    case 1: cv::cvtColor(out, rgb, cv::COLOR_GRAY2RGB); break;
    case 3: cv::cvtColor(out, rgb, cv::COLOR_BGR2RGB); break;
    default: cv::cvtColor(out, rgb, cv::COLOR_BGRA2RGB); break;
  }
  out = rgb;
  if (sixteen) out.convertTo(out, CV_32S);
  const auto hwc = at::from_blob(out.data, {out.rows, out.cols, 3}, sixteen ? at::kInt : at::kByte);
  return hwc.permute({2, 0, 1}).to(at::kFloat).div_(sixteen ? 65535.f : 255.f).contiguous();
}

}  // namespace

at::Tensor undistort_image(const at::Tensor& image, const Undistortion& u, const std::string& file) {
  TRIG_CHECK(image.dim() == 3 && image.size(0) == 3 && image.size(1) == u.in_height && image.size(2) == u.in_width, file,
             "", "image is ", image.sizes(), ", the calibration expects [3,", u.in_height, ",", u.in_width, "]");
  if (u.identity && u.out_width == u.in_width && u.out_height == u.in_height) return image;
  const auto tables = remap_cache().get(u);
  // Plane by plane, straight on the [3,H,W] memory (no HWC copies).
  const auto src = image.to(at::kFloat).contiguous();
  auto out = at::empty({3, u.out_height, u.out_width}, at::kFloat);
  for (int64_t c = 0; c < 3; ++c) {
    const cv::Mat s(static_cast<int>(u.in_height), static_cast<int>(u.in_width), CV_32FC1, src[c].data_ptr<float>());
    cv::Mat d(static_cast<int>(u.out_height), static_cast<int>(u.out_width), CV_32FC1, out[c].data_ptr<float>());
    cv::remap(s, d, tables->map1, tables->map2, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  }
  return out;
}

// ---- scenes -----------------------------------------------------------------------------------------
namespace {

using reader_support::ExtraOptions;
using reader_support::SceneSelection;

struct Field {
  const std::string& file;
  std::string path;  // e.g. "[3].cams.CAM_F0"
  Field sub(const std::string& key) const { return Field{file, path + "." + key}; }
  const PickleValue& get(const PickleValue& dict, const std::string& key) const {
    TRIG_CHECK(dict.is(K::Dict), file, path, "expected a dict, got ", dict.type_name());
    const PickleValue* v = dict.find(key);
    TRIG_CHECK(v != nullptr, file, path + "." + key, "required key is missing");
    return *v;
  }
  const PickleValue* find(const PickleValue& dict, const std::string& key) const {
    TRIG_CHECK(dict.is(K::Dict), file, path, "expected a dict, got ", dict.type_name());
    return dict.find(key);
  }
  std::string str(const PickleValue& dict, const std::string& key) const {
    const auto& v = get(dict, key);
    TRIG_CHECK(v.is(K::String), file, path + "." + key, "expected a string, got ", v.type_name());
    return v.as_string();
  }
  int64_t integer(const PickleValue& dict, const std::string& key) const {
    const auto& v = get(dict, key);
    if (v.is(K::Int)) return v.as_int();
    TRIG_CHECK(v.is(K::Object), file, path + "." + key, "expected an integer, got ", v.type_name());
    const NumpyArray a = to_numpy_array(v, file, path + "." + key);  // a numpy integer scalar
    TRIG_CHECK(a.shape.empty() && a.values.size() == 1 && a.dtype[0] != 'f', file, path + "." + key,
               "expected an integer, got ", v.type_name());
    return static_cast<int64_t>(a.values[0]);
  }
  Eigen::MatrixXd matrix(const PickleValue& dict, const std::string& key, int64_t rows, int64_t cols) const {
    return to_matrix(get(dict, key), file, path + "." + key, rows, cols);
  }
  // A 4x4 `key`, or `key`_translation (3) + `key`_rotation (wxyz).
  Eigen::Matrix4d transform(const PickleValue& dict, const std::string& key) const {
    Eigen::Matrix4d T;
    if (find(dict, key) != nullptr) {
      T = matrix(dict, key, 4, 4);
    } else {
      const Eigen::Vector4d q = matrix(dict, key + "_rotation", 4, 1);
      TRIG_CHECK(std::abs(q.norm() - 1) < 1e-3, file, path + "." + key + "_rotation", "is not a unit quaternion (norm ",
                 q.norm(), ")");
      T = geometry::rigid_from_quat_wxyz(q, matrix(dict, key + "_translation", 3, 1));
    }
    TRIG_CHECK(geometry::is_rigid(T), file, path + "." + key, "is not a rigid transform");
    return T;
  }
};

struct ParsedFrame {
  std::string token, scene_token, scene_name, log_name;
  int64_t timestamp = 0;
  std::string lidar_path;
  Eigen::Matrix4d world_from_ego, ego_from_lidar;
  std::vector<std::string> images;
  std::vector<Eigen::Matrix4d> lidar_from_cam;
  std::vector<Eigen::Matrix3d> K;
  std::vector<Eigen::Matrix<double, 5, 1>> distortion;
  size_t index = 0;
};

ParsedFrame parse_frame(const PickleValue& item, size_t index, const std::string& file) {
  const Field f{file, "[" + std::to_string(index) + "]"};
  ParsedFrame out;
  out.index = index;
  out.token = f.str(item, "token");
  out.timestamp = f.integer(item, "timestamp");
  out.log_name = f.str(item, "log_name");
  out.scene_token = f.str(item, "scene_token");
  out.scene_name = f.str(item, "scene_name");
  out.lidar_path = f.str(item, "lidar_path");
  out.world_from_ego = f.transform(item, "ego2global");
  out.ego_from_lidar = f.transform(item, "lidar2ego");
  const PickleValue& cams = f.get(item, "cams");
  const Field fc = f.sub("cams");
  for (const auto& name : openscene_camera_names()) {
    const PickleValue& cam = fc.get(cams, name);
    const Field fk = fc.sub(name);
    out.images.push_back(fk.str(cam, "data_path"));
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T.topLeftCorner<3, 3>() = fk.matrix(cam, "sensor2lidar_rotation", 3, 3);
    T.topRightCorner<3, 1>() = fk.matrix(cam, "sensor2lidar_translation", 3, 1);
    TRIG_CHECK(geometry::is_rigid(T), file, fk.path + ".sensor2lidar_rotation", "is not a rotation matrix");
    out.lidar_from_cam.push_back(T);
    const Eigen::Matrix3d K = fk.matrix(cam, "cam_intrinsic", 3, 3);
    TRIG_CHECK(K(0, 0) > 0 && K(1, 1) > 0 && K(0, 1) == 0 && K(1, 0) == 0 && K(2, 0) == 0 && K(2, 1) == 0 && K(2, 2) == 1,
               file, fk.path + ".cam_intrinsic", "not a pinhole matrix [[fx,0,cx],[0,fy,cy],[0,0,1]] with fx, fy > 0");
    out.K.push_back(K);
    out.distortion.push_back(fk.matrix(cam, "distortion", 5, 1));
  }
  return out;
}

std::vector<fs::path> list_logs(const fs::path& logs) {
  std::error_code ec;
  if (fs::is_regular_file(logs, ec)) return {logs};
  TRIG_CHECK(fs::is_directory(logs, ec), logs.string(), "logs", "not a .pkl file or a folder of them");
  std::vector<fs::path> out;
  for (auto it = fs::directory_iterator(logs, ec); !ec && it != fs::directory_iterator(); it.increment(ec)) {
    if (it->is_regular_file(ec) && it->path().extension() == ".pkl") out.push_back(it->path());
  }
  std::sort(out.begin(), out.end());
  TRIG_CHECK(!out.empty(), logs.string(), "logs", "no .pkl files found");
  return out;
}

}  // namespace

at::Tensor OpenSceneScene::image(size_t frame, size_t camera) const {
  const auto& path = image_path(frame, camera);
  const auto& u = undistort_.at(camera);
  if (!u.identity) return read_undistorted_rgb(path, u);
  auto img = io::read_image_rgb(path);
  TRIG_CHECK(img.size(1) == u.in_height && img.size(2) == u.in_width, path.string(), "", "image is ", img.size(2), "x",
             img.size(1), ", expected ", u.in_width, "x", u.in_height, " (set the reader options image_width/image_height)");
  return img;
}

at::Tensor OpenSceneScene::depth(size_t frame, size_t camera) const {
  const auto& cam = info_.cameras.at(camera);
  const auto in_cam = transform_points(cam_from_lidar(frame, camera), lidar_points(frame));
  return depth_from_points(in_cam, cam.K, cam.width, cam.height);
}

at::Tensor OpenSceneScene::image_on_grid(size_t frame, size_t camera, int64_t width, int64_t height, bool reduced) const {
  const auto& path = image_path(frame, camera);
  const auto& u = undistort_.at(camera);
  return u.identity ? io::read_image_rgb_resized(path, u.in_width, u.in_height, width, height, reduced)
                    : read_undistorted_rgb(path, u, width, height);
}

at::Tensor OpenSceneScene::depth_on_grid(size_t frame, size_t camera, int64_t width, int64_t height) const {
  const auto& cam = info_.cameras.at(camera);
  return depth_from_points(lidar_points(frame), cam_from_lidar(frame, camera), cam.K, cam.width, cam.height, width, height);
}

at::Tensor OpenSceneScene::lidar_points(size_t frame) const {
  {
    std::lock_guard<std::mutex> lock(cloud_mutex_);
    if (cloud_frame_ == frame) return cloud_xyz_;
  }
  const auto& path = lidar_path(frame);
  at::Tensor xyz = read_pcd(path).xyz(path.string());
  std::lock_guard<std::mutex> lock(cloud_mutex_);
  cloud_frame_ = frame;
  cloud_xyz_ = xyz;
  return xyz;
}

const Eigen::Matrix4d& OpenSceneScene::cam_from_lidar(size_t frame, size_t camera) const {
  return frames_.at(frame).cam_from_lidar.at(camera);
}

const Eigen::Matrix4d& OpenSceneScene::ego_from_cam_at(size_t frame, size_t camera) const {
  return frames_.at(frame).ego_from_cam.at(camera);
}

std::vector<std::shared_ptr<OpenSceneScene>> open_openscene(const ReaderOptions& options) {
  ExtraOptions extra(options, "openscene");
  const std::string subset = extra.get_string("subset", "");
  fs::path logs = extra.get_string("logs", "");
  fs::path blobs = extra.get_string("sensor_blobs", "");
  const fs::path root = options.root;
  TRIG_CHECK(!subset.empty() || (!logs.empty() && !blobs.empty()), options.root, "subset",
             "set subset (mini, trainval, test, ...) or both logs and sensor_blobs");
  if (logs.empty()) logs = root / "meta_datas" / subset;
  if (blobs.empty()) blobs = root / "sensor_blobs" / subset;
  const int64_t width = extra.get_int("image_width", 1920), height = extra.get_int("image_height", 1080);
  io::check_image_size(width, height, options.root, "image_width");
  const std::string mode = extra.get_string("undistort", "crop");
  TRIG_CHECK(mode == "crop" || mode == "keep_k" || mode == "none", options.root, "undistort",
             "must be crop, keep_k or none, got '", mode, "'");
  const bool check_files = extra.get_bool("check_files", true);
  const SceneSelection selection = SceneSelection::parse(options, extra, "openscene");
  extra.finish();
  std::error_code ec;
  if (check_files) TRIG_CHECK(fs::is_directory(blobs, ec), blobs.string(), "sensor_blobs", "not a folder");

  std::vector<std::shared_ptr<OpenSceneScene>> all;
  std::set<std::string> names;
  for (const auto& log : list_logs(logs)) {
    if (selection.wanted.empty() && selection.max_scenes > 0 &&
        std::count_if(all.begin(), all.end(), [&](const auto& s) { return selection.wants(s->info().scene); }) >=
            selection.max_scenes) {
      break;  // enough scenes; do not read the remaining logs
    }
    const std::string file = log.string();
    const PickleValue root_value = read_numpy_pickle(log);
    TRIG_CHECK(root_value.is(K::List), file, "", "expected a list of per-frame dicts, got ", root_value.type_name());
    const auto& items = root_value.as_list();
    TRIG_CHECK(!items.empty(), file, "", "the log has no frames");
    // Group by scene_token in order of first appearance.
    std::vector<std::string> order;
    std::map<std::string, std::vector<ParsedFrame>> groups;
    for (size_t i = 0; i < items.size(); ++i) {
      ParsedFrame pf = parse_frame(items[i], i, file);
      if (groups.count(pf.scene_token) == 0) order.push_back(pf.scene_token);
      groups[pf.scene_token].push_back(std::move(pf));
    }
    for (const auto& token : order) {
      const auto& frames = groups.at(token);
      const ParsedFrame& first = frames.front();
      const std::string where = "[" + std::to_string(first.index) + "]";
      TRIG_CHECK(names.insert(first.scene_name).second, file, where + ".scene_name", "duplicate scene name '",
                 first.scene_name, "'");
      auto scene = std::shared_ptr<OpenSceneScene>(new OpenSceneScene());
      scene->info_.dataset = "openscene";
      scene->info_.scene = first.scene_name;
      scene->log_name_ = first.log_name;
      for (size_t c = 0; c < openscene_camera_names().size(); ++c) {
        Undistortion u;
        try {
          u = make_undistortion(first.K[c], first.distortion[c], width, height, mode);
        } catch (const Error& e) {
          TRIG_FAIL(file, where + ".cams." + openscene_camera_names()[c] + ".distortion", e.reason());
        }
        CameraInfo cam;
        cam.name = openscene_camera_names()[c];
        cam.width = u.out_width;
        cam.height = u.out_height;
        cam.K = u.K_out;
        cam.ego_from_cam = first.ego_from_lidar * first.lidar_from_cam[c];
        scene->info_.cameras.push_back(cam);
        scene->undistort_.push_back(u);
      }
      for (const auto& pf : frames) {
        const std::string fw = "[" + std::to_string(pf.index) + "]";
        TRIG_CHECK(pf.scene_name == first.scene_name && pf.log_name == first.log_name, file, fw + ".scene_name",
                   "frames of scene token ", token, " disagree on the scene or log name");
        if (!scene->frames_.empty()) {
          TRIG_CHECK(pf.timestamp > scene->info_.frames.back().timestamp_us, file, fw + ".timestamp",
                     "timestamps of scene ", first.scene_name, " must increase in file order");
        }
        OpenSceneScene::Frame frame;
        frame.token = pf.token;
        frame.lidar = blobs / pf.lidar_path;
        TRIG_CHECK(!check_files || fs::is_regular_file(frame.lidar, ec), file, fw + ".lidar_path", "file not found: ",
                   frame.lidar.string());
        FrameInfo info;
        info.timestamp_us = pf.timestamp;
        info.world_from_ego = pf.world_from_ego;
        for (size_t c = 0; c < openscene_camera_names().size(); ++c) {
          const std::string fk = fw + ".cams." + openscene_camera_names()[c];
          TRIG_CHECK((pf.K[c] - first.K[c]).cwiseAbs().maxCoeff() <= 1e-9 &&
                         (pf.distortion[c] - first.distortion[c]).cwiseAbs().maxCoeff() <= 1e-12,
                     file, fk + ".cam_intrinsic", "the intrinsics or distortion of ", openscene_camera_names()[c],
                     " change within scene ", first.scene_name);
          const fs::path img = blobs / pf.images[c];
          TRIG_CHECK(!check_files || fs::is_regular_file(img, ec), file, fk + ".data_path", "file not found: ", img.string());
          frame.images.push_back(img);
          frame.cam_from_lidar.push_back(geometry::invert_rigid(pf.lidar_from_cam[c]));
          frame.ego_from_cam.push_back(pf.ego_from_lidar * pf.lidar_from_cam[c]);
          info.images.push_back(img.string());
          info.depth.push_back(frame.lidar.string());
        }
        scene->info_.frames.push_back(std::move(info));
        scene->frames_.push_back(std::move(frame));
      }
      all.push_back(std::move(scene));
    }
  }
  std::vector<std::string> available;
  for (const auto& s : all) available.push_back(s->info().scene);
  const auto chosen = selection.select(available);
  const std::set<std::string> keep(chosen.begin(), chosen.end());
  std::vector<std::shared_ptr<OpenSceneScene>> out;
  for (auto& s : all) {
    if (keep.count(s->info().scene) != 0) out.push_back(std::move(s));
  }
  TRIG_CHECK(!out.empty(), options.root, "split", "no OpenScene scenes selected");
  return out;
}

void register_openscene_reader() {
  register_reader("openscene", [](const ReaderOptions& o) {
    const auto scenes = open_openscene(o);
    return std::vector<ScenePtr>(scenes.begin(), scenes.end());
  });
}

}  // namespace trig::data
