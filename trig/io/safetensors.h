#pragma once
// safetensors (https://github.com/huggingface/safetensors), the model's native weight format.
//
// Layout: u64 little-endian N | N bytes of JSON header | data region.
// The header is one JSON object: "__metadata__" (optional, string -> string) and, per tensor,
//   "name": {"dtype": "F32", "shape": [d0, d1, ...], "data_offsets": [begin, end]}
// with offsets relative to the start of the data region, C-contiguous little-endian data.
// Supported dtypes: F64 F32 F16 BF16 I64 I32 I16 I8 U8 BOOL (others, e.g. F8_E4M3 or U16, are
// rejected by name: LibTorch 1.13 has no such scalar types).
//
// The reader validates everything the official spec requires and fails with a trig::Error naming
// the file (and the tensor) otherwise: header length within the file, a JSON object without
// duplicate keys, known dtypes, shapes of non-negative integers, offsets inside the data region with
// end - begin == numel * element size, no overlaps, and no holes or unused bytes (the data region is
// exactly covered by the tensors, which rules out polyglot files).
//
// Tensors returned by the reader are CPU tensors viewing the memory map (zero copy); each keeps the
// map alive through its deleter, so they outlive the SafetensorsFile. The map is copy-on-write:
// writing into such a tensor never changes the file. A tensor whose offset is not aligned to its
// element size is copied instead (unaligned element access is undefined behaviour).

#include <ATen/core/Tensor.h>

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

namespace trig::io {

class MappedFile;

// Name -> value, in a chosen order (state dicts, predictions).
using NamedTensors = std::vector<std::pair<std::string, at::Tensor>>;
// The tensor called `name` in `tensors`, or nullptr (a linear search: for lookups outside hot loops).
inline const at::Tensor* find_tensor(const NamedTensors& tensors, const std::string& name) {
  for (const auto& [k, v] : tensors)
    if (k == name) return &v;
  return nullptr;
}

struct SafetensorsInfo {
  at::ScalarType dtype;
  std::vector<int64_t> shape;
  std::uint64_t begin = 0, end = 0;  // byte offsets inside the data region
  std::uint64_t bytes() const { return end - begin; }
};

// safetensors dtype name ("F32") <-> ATen scalar type. Unknown names / types are trig::Errors
// (`file` and `field` only label the error).
at::ScalarType safetensors_dtype_from_name(const std::string& name, const std::string& file = "",
                                           const std::string& field = "");
std::string safetensors_dtype_name(at::ScalarType type);  // throws for unsupported types

class SafetensorsFile {
 public:
  // Maps and validates the whole header; no tensor data is touched.
  static SafetensorsFile open(const std::filesystem::path& path);

  const std::string& path() const { return path_; }
  // Tensor names in file order (sorted by data offset).
  const std::vector<std::string>& keys() const { return keys_; }
  bool has(const std::string& name) const { return index_.count(name) != 0; }
  // Unknown name: trig::Error naming the file, the tensor and the closest existing key.
  const SafetensorsInfo& info(const std::string& name) const;
  // CPU tensor viewing the mapped bytes (see the header comment).
  at::Tensor tensor(const std::string& name) const;
  // Every tensor, in file order.
  NamedTensors load_all() const;
  const std::map<std::string, std::string>& metadata() const { return metadata_; }

 private:
  SafetensorsFile() = default;
  std::string path_;
  std::shared_ptr<MappedFile> map_;
  std::uint64_t data_start_ = 0;  // 8 + header length
  std::vector<std::string> keys_;
  std::unordered_map<std::string, SafetensorsInfo> index_;
  std::map<std::string, std::string> metadata_;
};

// Writes `tensors` (in this order; names unique, non-empty, not "__metadata__"; supported dtypes;
// any device and layout — they are made contiguous CPU) and `metadata` as a safetensors file, the
// header padded with spaces to a multiple of 8 bytes so the data region starts 8-byte aligned
// (tensors follow each other without padding, as the official writer does). Written atomically
// (write_file_atomic).
void save_safetensors(const std::filesystem::path& path, const NamedTensors& tensors,
                      const std::map<std::string, std::string>& metadata = {});

}  // namespace trig::io
