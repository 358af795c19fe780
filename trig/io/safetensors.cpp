#include "trig/io/safetensors.h"

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstring>
#include <limits>
#include <unordered_set>

#include "trig/core/error.h"
#include "trig/io/file.h"

// The data region is raw little-endian bytes viewed in place.
static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "trig::io assumes a little-endian host");

namespace trig::io {
namespace {

using json = nlohmann::json;

// The official implementation refuses headers above 100 MB; so do we (a hostile length could
// otherwise make us parse gigabytes of JSON).
constexpr std::uint64_t kMaxHeaderBytes = 100u * 1000u * 1000u;

struct DtypeName {
  const char* name;
  at::ScalarType type;
};
constexpr DtypeName kDtypes[] = {
    {"F64", at::kDouble}, {"F32", at::kFloat}, {"F16", at::kHalf},  {"BF16", at::kBFloat16},
    {"I64", at::kLong},   {"I32", at::kInt},   {"I16", at::kShort}, {"I8", at::kChar},
    {"U8", at::kByte},    {"BOOL", at::kBool},
};

// Levenshtein distance, for "did you mean" hints only.
std::size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diag = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diag = up;
    }
  }
  return row[b.size()];
}

std::uint64_t read_u64_le(const std::uint8_t* p) {
  std::uint64_t v = 0;
  std::memcpy(&v, p, sizeof v);  // memcpy: the map gives no alignment guarantee for callers
  return v;
}

std::uint64_t json_uint(const json& v, const std::string& file, const std::string& field, const char* what) {
  if (!v.is_number_integer()) TRIG_FAIL(file, field, what, " must be a non-negative integer, got ", v.dump());
  if (v.is_number_unsigned()) return v.get<std::uint64_t>();
  const auto s = v.get<std::int64_t>();
  if (s < 0) TRIG_FAIL(file, field, what, " must be a non-negative integer, got ", s);
  return static_cast<std::uint64_t>(s);
}

}  // namespace

at::ScalarType safetensors_dtype_from_name(const std::string& name, const std::string& file,
                                           const std::string& field) {
  for (const auto& d : kDtypes) {
    if (name == d.name) return d.type;
  }
  TRIG_FAIL(file, field, "unknown or unsupported dtype '", name,
            "' (supported: F64 F32 F16 BF16 I64 I32 I16 I8 U8 BOOL)");
}

std::string safetensors_dtype_name(at::ScalarType type) {
  for (const auto& d : kDtypes) {
    if (type == d.type) return d.name;
  }
  TRIG_FAIL("", "", "dtype ", c10::toString(type), " cannot be stored in safetensors");
}

SafetensorsFile SafetensorsFile::open(const std::filesystem::path& path) {
  SafetensorsFile f;
  f.path_ = path.string();
  f.map_ = std::make_shared<MappedFile>(path);
  const std::string& file = f.path_;
  const std::uint64_t file_size = f.map_->size();
  if (file_size < 8) TRIG_FAIL(file, "", "truncated: ", file_size, " bytes, shorter than the 8-byte header length");
  const std::uint8_t* base = f.map_->data();
  const std::uint64_t header_len = read_u64_le(base);
  if (header_len > file_size - 8) {
    TRIG_FAIL(file, "", "truncated or corrupt: header length ", header_len, " exceeds the ", file_size - 8,
              " bytes after the length field");
  }
  if (header_len > kMaxHeaderBytes) TRIG_FAIL(file, "", "header length ", header_len, " exceeds the 100 MB limit");
  if (header_len < 2 || base[8] != '{') TRIG_FAIL(file, "", "header is not a JSON object (must start with '{')");
  f.data_start_ = 8 + header_len;
  const std::uint64_t data_size = file_size - f.data_start_;

  {
    // A valid header nests 3 levels deep; refuse pathological nesting before handing it to the parser.
    const char* text = reinterpret_cast<const char*>(base + 8);
    int depth = 0;
    bool in_string = false;
    for (std::uint64_t i = 0; i < header_len; ++i) {
      const char c = text[i];
      if (in_string) {
        if (c == '\\') ++i;
        else if (c == '"') in_string = false;
      } else if (c == '"') {
        in_string = true;
      } else if (c == '{' || c == '[') {
        if (++depth > 16) TRIG_FAIL(file, "", "header JSON is nested more than 16 levels deep");
      } else if (c == '}' || c == ']') {
        --depth;
      }
    }
  }
  // Parse, rejecting duplicate keys at any level (nlohmann would silently keep one of them).
  std::vector<std::unordered_set<std::string>> open_objects;
  std::string duplicate;
  json header;
  try {
    const char* text = reinterpret_cast<const char*>(base + 8);
    header = json::parse(text, text + header_len, [&](int, json::parse_event_t event, json& parsed) {
      if (event == json::parse_event_t::object_start) {
        open_objects.emplace_back();
      } else if (event == json::parse_event_t::object_end) {
        if (!open_objects.empty()) open_objects.pop_back();
      } else if (event == json::parse_event_t::key && duplicate.empty() && !open_objects.empty()) {
        std::string key = parsed.get<std::string>();
        if (!open_objects.back().insert(key).second) duplicate = std::move(key);
      }
      return true;
    });
  } catch (const json::exception& e) {
    TRIG_FAIL(file, "", "header is not valid JSON: ", e.what());
  }
  if (!duplicate.empty()) TRIG_FAIL(file, duplicate, "duplicate key in header");
  if (!header.is_object()) TRIG_FAIL(file, "", "header is not a JSON object");

  struct Entry {
    std::string name;
    SafetensorsInfo info;
  };
  std::vector<Entry> entries;
  entries.reserve(header.size());
  for (auto it = header.begin(); it != header.end(); ++it) {
    const std::string& name = it.key();
    const json& v = it.value();
    if (name == "__metadata__") {
      if (!v.is_object()) TRIG_FAIL(file, name, "must be an object of strings");
      for (auto m = v.begin(); m != v.end(); ++m) {
        if (!m.value().is_string()) TRIG_FAIL(file, "__metadata__." + m.key(), "metadata values must be strings, got ", m.value().dump());
        f.metadata_[m.key()] = m.value().get<std::string>();
      }
      continue;
    }
    if (!v.is_object()) TRIG_FAIL(file, name, "tensor entry must be an object, got ", v.dump());
    for (auto field = v.begin(); field != v.end(); ++field) {
      if (field.key() != "dtype" && field.key() != "shape" && field.key() != "data_offsets") {
        TRIG_FAIL(file, name, "unknown field '", field.key(), "' in tensor entry");
      }
    }
    if (!v.contains("dtype") || !v["dtype"].is_string()) TRIG_FAIL(file, name, "missing or non-string 'dtype'");
    if (!v.contains("shape") || !v["shape"].is_array()) TRIG_FAIL(file, name, "missing or non-list 'shape'");
    if (!v.contains("data_offsets") || !v["data_offsets"].is_array() || v["data_offsets"].size() != 2) {
      TRIG_FAIL(file, name, "missing 'data_offsets' or it is not a [begin, end] pair");
    }
    Entry e;
    e.name = name;
    e.info.dtype = safetensors_dtype_from_name(v["dtype"].get<std::string>(), file, name);
    // numel * element size, overflow-checked; it must equal end - begin anyway.
    std::uint64_t bytes = c10::elementSize(e.info.dtype);
    bool overflow = false;
    for (const json& d : v["shape"]) {
      const std::uint64_t dim = json_uint(d, file, name, "shape entries");
      if (dim > static_cast<std::uint64_t>(std::numeric_limits<int64_t>::max())) overflow = true;
      e.info.shape.push_back(static_cast<int64_t>(dim));
      if (!overflow && __builtin_mul_overflow(bytes, dim, &bytes)) overflow = true;
    }
    e.info.begin = json_uint(v["data_offsets"][0], file, name, "data_offsets");
    e.info.end = json_uint(v["data_offsets"][1], file, name, "data_offsets");
    if (e.info.begin > e.info.end) TRIG_FAIL(file, name, "data_offsets begin ", e.info.begin, " > end ", e.info.end);
    if (e.info.end > data_size) {
      TRIG_FAIL(file, name, "data_offsets [", e.info.begin, ", ", e.info.end, "] out of range: the data region has ",
                data_size, " bytes (file truncated?)");
    }
    if (overflow || bytes != e.info.end - e.info.begin) {
      TRIG_FAIL(file, name, "size mismatch: shape ", v["shape"].dump(), " of ", v["dtype"].get<std::string>(), " needs ",
                overflow ? std::string("more than 2^64") : std::to_string(bytes), " bytes, data_offsets span ",
                e.info.end - e.info.begin);
    }
    entries.push_back(std::move(e));
  }

  // The tensors must tile the data region exactly: sorted by offset, each begins where the
  // previous ended, the last ends at the end of the file.
  std::stable_sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) {
    return a.info.begin != b.info.begin ? a.info.begin < b.info.begin : a.info.end < b.info.end;
  });
  std::uint64_t cursor = 0;
  const Entry* previous = nullptr;
  for (const Entry& e : entries) {
    if (e.info.begin < cursor) {
      TRIG_FAIL(file, e.name, "data_offsets [", e.info.begin, ", ", e.info.end, "] overlap tensor '", previous->name,
                "' [", previous->info.begin, ", ", previous->info.end, "]");
    }
    if (e.info.begin > cursor) {
      TRIG_FAIL(file, e.name, "hole in the data region: bytes [", cursor, ", ", e.info.begin, ") belong to no tensor");
    }
    cursor = e.info.end;
    previous = &e;
  }
  if (cursor != data_size) {
    TRIG_FAIL(file, "", "unused bytes in the data region: bytes [", cursor, ", ", data_size, ") belong to no tensor");
  }
  for (Entry& e : entries) {
    f.keys_.push_back(e.name);
    f.index_.emplace(std::move(e.name), std::move(e.info));
  }
  return f;
}

const SafetensorsInfo& SafetensorsFile::info(const std::string& name) const {
  const auto it = index_.find(name);
  if (it != index_.end()) return it->second;
  if (keys_.empty()) TRIG_FAIL(path_, name, "no such tensor (the file holds no tensors)");
  const std::string* best = &keys_.front();
  std::size_t best_d = std::numeric_limits<std::size_t>::max();
  for (const auto& k : keys_) {
    const std::size_t d = edit_distance(name, k);
    if (d < best_d) {
      best_d = d;
      best = &k;
    }
  }
  TRIG_FAIL(path_, name, "no such tensor (", keys_.size(), " tensors; closest key: '", *best, "')");
}

at::Tensor SafetensorsFile::tensor(const std::string& name) const {
  const SafetensorsInfo& i = info(name);
  const auto options = at::TensorOptions().dtype(i.dtype).device(at::kCPU);
  if (i.bytes() == 0) return at::empty(i.shape, options);
  std::uint8_t* p = const_cast<std::uint8_t*>(map_->data()) + data_start_ + i.begin;  // copy-on-write map
  if (i.dtype == at::kBool) {
    // Any byte other than 0/1 in a C++ bool is undefined behaviour: reject it.
    for (std::uint64_t k = 0; k < i.bytes(); ++k) {
      if (p[k] > 1) TRIG_FAIL(path_, name, "BOOL tensor holds byte value ", int(p[k]), " (must be 0 or 1)");
    }
  }
  if (reinterpret_cast<std::uintptr_t>(p) % c10::elementSize(i.dtype) != 0) {
    // Unaligned elements: copy bytewise into an aligned tensor rather than view them.
    at::Tensor t = at::empty(i.shape, options);
    std::memcpy(t.data_ptr(), p, i.bytes());
    return t;
  }
  std::shared_ptr<MappedFile> keep = map_;
  return at::from_blob(p, i.shape, [keep](void*) {}, options);
}

NamedTensors SafetensorsFile::load_all() const {
  NamedTensors out;
  out.reserve(keys_.size());
  for (const auto& k : keys_) out.emplace_back(k, tensor(k));
  return out;
}

void save_safetensors(const std::filesystem::path& path, const NamedTensors& tensors,
                      const std::map<std::string, std::string>& metadata) {
  const std::string file = path.string();
  nlohmann::ordered_json header = nlohmann::ordered_json::object();
  if (!metadata.empty()) header["__metadata__"] = metadata;
  std::vector<at::Tensor> data;
  data.reserve(tensors.size());
  std::unordered_set<std::string> names;
  std::uint64_t offset = 0;
  for (const auto& [name, t] : tensors) {
    if (name.empty()) TRIG_FAIL(file, "", "tensor name must not be empty");
    if (name == "__metadata__") TRIG_FAIL(file, name, "'__metadata__' is reserved and cannot name a tensor");
    if (!names.insert(name).second) TRIG_FAIL(file, name, "duplicate tensor name");
    if (!t.defined()) TRIG_FAIL(file, name, "undefined tensor");
    std::string dtype;
    try {
      dtype = safetensors_dtype_name(t.scalar_type());
    } catch (const trig::Error& e) {
      TRIG_FAIL(file, name, e.reason());
    }
    at::Tensor c = t.to(at::kCPU).contiguous();
    if (c.layout() != at::kStrided) TRIG_FAIL(file, name, "only dense (strided) tensors can be saved");
    const std::uint64_t bytes = c.nbytes();
    header[name] = {{"dtype", dtype}, {"shape", c.sizes().vec()}, {"data_offsets", {offset, offset + bytes}}};
    offset += bytes;
    data.push_back(std::move(c));
  }
  std::string text = header.dump();
  text.append((8 - text.size() % 8) % 8, ' ');
  write_file_atomic(path, [&](const ByteSink& sink) {
    const std::uint64_t n = text.size();
    std::uint8_t len[8];
    std::memcpy(len, &n, sizeof n);
    sink(len, sizeof len);
    sink(text.data(), text.size());
    for (const at::Tensor& c : data) {
      if (c.nbytes() > 0) sink(c.data_ptr(), c.nbytes());
    }
  });
}

}  // namespace trig::io
