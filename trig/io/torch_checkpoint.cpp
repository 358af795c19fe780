#include "trig/io/torch_checkpoint.h"

#include <ATen/ATen.h>
#include <caffe2/serialize/inline_container.h>
#include <caffe2/serialize/read_adapter_interface.h>
#include <zip.h>

#include <cstring>
#include <map>
#include <memory>
#include <unordered_set>

#include "trig/core/error.h"
#include "trig/io/file.h"

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "trig::io assumes a little-endian host");

namespace trig::io {
namespace {

namespace ser = caffe2::serialize;

// Lets PyTorchStreamReader read from our memory map, so that a missing / unreadable / directory
// path gets the same trig::Error as every other reader, and reads past the end cannot happen.
class MappedReadAdapter final : public ser::ReadAdapterInterface {
 public:
  explicit MappedReadAdapter(std::shared_ptr<const MappedFile> map) : map_(std::move(map)) {}
  size_t size() const override { return map_->size(); }
  size_t read(uint64_t pos, void* buf, size_t n, const char* /*what*/) const override {
    if (pos >= map_->size()) return 0;
    const size_t k = std::min<uint64_t>(n, map_->size() - pos);
    std::memcpy(buf, map_->data() + pos, k);
    return k;
  }

 private:
  std::shared_ptr<const MappedFile> map_;
};

// First line of a c10::Error (its message without the C++ backtrace).
std::string c10_message(const c10::Error& e) {
  std::string m = e.what_without_backtrace();
  const auto nl = m.find('\n');
  return nl == std::string::npos ? m : m.substr(0, nl);
}

struct StorageType {
  const char* name;
  at::ScalarType dtype;
};
constexpr StorageType kStorageTypes[] = {
    {"torch.DoubleStorage", at::kDouble}, {"torch.FloatStorage", at::kFloat}, {"torch.HalfStorage", at::kHalf},
    {"torch.BFloat16Storage", at::kBFloat16}, {"torch.LongStorage", at::kLong}, {"torch.IntStorage", at::kInt},
    {"torch.ShortStorage", at::kShort}, {"torch.CharStorage", at::kChar}, {"torch.ByteStorage", at::kByte},
    {"torch.BoolStorage", at::kBool}, {"torch.UntypedStorage", at::kByte}, {"torch.storage.UntypedStorage", at::kByte},
};
constexpr StorageType kDtypeGlobals[] = {
    {"torch.float64", at::kDouble}, {"torch.float32", at::kFloat}, {"torch.float16", at::kHalf},
    {"torch.bfloat16", at::kBFloat16}, {"torch.int64", at::kLong}, {"torch.int32", at::kInt},
    {"torch.int16", at::kShort}, {"torch.int8", at::kChar}, {"torch.uint8", at::kByte}, {"torch.bool", at::kBool},
};

at::ScalarType lookup(const StorageType* table, std::size_t n, const std::string& name, const char* what) {
  for (std::size_t i = 0; i < n; ++i) {
    if (name == table[i].name) return table[i].dtype;
  }
  TRIG_FAIL("", "", "unsupported ", what, " '", name, "'");
}

// Checks that a view (offset, sizes, strides in elements) stays inside a storage of `numel`
// elements; overflow-safe.
void check_view_bounds(int64_t storage_numel, int64_t offset, const std::vector<int64_t>& sizes,
                       const std::vector<int64_t>& strides) {
  if (sizes.size() != strides.size()) TRIG_FAIL("", "", "tensor has ", sizes.size(), " sizes but ", strides.size(), " strides");
  if (offset < 0) TRIG_FAIL("", "", "negative storage offset ", offset);
  bool empty = false;
  for (std::size_t i = 0; i < sizes.size(); ++i) {
    if (sizes[i] < 0) TRIG_FAIL("", "", "negative size ", sizes[i], " in dimension ", i);
    if (strides[i] < 0) TRIG_FAIL("", "", "negative stride ", strides[i], " in dimension ", i);
    if (sizes[i] == 0) empty = true;
  }
  if (empty) {
    if (offset > storage_numel) TRIG_FAIL("", "", "storage offset ", offset, " is out of storage bounds (", storage_numel, " elements)");
    return;
  }
  int64_t last = offset;
  bool overflow = false;
  for (std::size_t i = 0; i < sizes.size(); ++i) {
    int64_t step = 0;
    overflow = overflow || __builtin_mul_overflow(sizes[i] - 1, strides[i], &step) || __builtin_add_overflow(last, step, &last);
  }
  if (overflow || last >= storage_numel) {
    std::string shape;
    for (std::size_t i = 0; i < sizes.size(); ++i) shape += (i ? "," : "") + std::to_string(sizes[i]);
    std::string stride;
    for (std::size_t i = 0; i < strides.size(); ++i) stride += (i ? "," : "") + std::to_string(strides[i]);
    TRIG_FAIL("", "", "view (size [", shape, "], stride [", stride, "], offset ", offset,
              ") is out of storage bounds: it reaches element ", overflow ? std::string("> 2^63") : std::to_string(last),
              " of a storage with ", storage_numel, " elements");
  }
}

std::vector<int64_t> int_tuple(const PickleValue& v, const char* what) {
  std::vector<int64_t> out;
  if (!v.is(PickleValue::Kind::Tuple) && !v.is(PickleValue::Kind::List)) {
    TRIG_FAIL("", "", what, " must be a tuple of ints, got ", v.type_name());
  }
  for (const auto& x : v.as_sequence()) {
    if (!x.is(PickleValue::Kind::Int)) TRIG_FAIL("", "", what, " must be a tuple of ints, got ", v.repr(80));
    out.push_back(x.as_int());
  }
  return out;
}

// A tensor viewing `storage_value` (a Storage PickleValue) as `dtype`.
PickleValue rebuild_tensor(const PickleValue& storage_value, at::ScalarType dtype, const PickleValue& offset_v,
                           const PickleValue& size_v, const PickleValue& stride_v) {
  if (!storage_value.is(PickleValue::Kind::Storage)) {
    TRIG_FAIL("", "", "tensor storage must come from a persistent id, got ", storage_value.type_name());
  }
  if (!offset_v.is(PickleValue::Kind::Int)) TRIG_FAIL("", "", "storage offset must be an int, got ", offset_v.type_name());
  const c10::Storage& storage = storage_value.as_storage();
  const auto item = static_cast<int64_t>(c10::elementSize(dtype));
  const int64_t storage_numel = static_cast<int64_t>(storage.nbytes()) / item;
  const int64_t offset = offset_v.as_int();
  const std::vector<int64_t> sizes = int_tuple(size_v, "tensor size");
  const std::vector<int64_t> strides = int_tuple(stride_v, "tensor stride");
  check_view_bounds(storage_numel, offset, sizes, strides);
  at::Tensor t = at::empty({0}, at::TensorOptions().dtype(dtype).device(at::kCPU));
  t.set_(storage, offset, sizes, strides);
  return PickleValue::tensor(std::move(t));
}

void check_no_metadata(const PickleValue::Items& a, std::size_t index) {
  if (a.size() > index && !a[index].is_none() && !(a[index].is(PickleValue::Kind::Dict) && a[index].as_dict().empty())) {
    TRIG_FAIL("", "", "tensor metadata ", a[index].repr(60), " is not supported");
  }
}

// torch._utils._rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad, backward_hooks[, metadata])
PickleValue rebuild_tensor_v2(const PickleValue&, const PickleValue& args, const PickleValue&) {
  const auto& a = args.as_tuple();
  if (a.size() != 6 && a.size() != 7) TRIG_FAIL("", "", "_rebuild_tensor_v2 expects 6 or 7 arguments, got ", a.size());
  check_no_metadata(a, 6);
  if (!a[0].is(PickleValue::Kind::Storage)) TRIG_FAIL("", "", "tensor storage must come from a persistent id, got ", a[0].type_name());
  return rebuild_tensor(a[0], a[0].storage_dtype(), a[1], a[2], a[3]);
}

// torch._utils._rebuild_tensor_v3(storage, storage_offset, size, stride, requires_grad, backward_hooks, dtype[, metadata])
PickleValue rebuild_tensor_v3(const PickleValue&, const PickleValue& args, const PickleValue&) {
  const auto& a = args.as_tuple();
  if (a.size() != 7 && a.size() != 8) TRIG_FAIL("", "", "_rebuild_tensor_v3 expects 7 or 8 arguments, got ", a.size());
  check_no_metadata(a, 7);
  if (!a[6].is(PickleValue::Kind::Global)) TRIG_FAIL("", "", "_rebuild_tensor_v3 dtype must be a torch dtype, got ", a[6].type_name());
  const at::ScalarType dtype = lookup(kDtypeGlobals, std::size(kDtypeGlobals), a[6].qualified_name(), "dtype");
  return rebuild_tensor(a[0], dtype, a[1], a[2], a[3]);
}

// torch._utils._rebuild_parameter(data, requires_grad, backward_hooks) and
// _rebuild_parameter_with_state(data, requires_grad, backward_hooks, state): the data tensor.
PickleValue rebuild_parameter(const PickleValue& global, const PickleValue& args, const PickleValue&) {
  const auto& a = args.as_tuple();
  const std::size_t want = global.global_name() == "_rebuild_parameter" ? 3 : 4;
  if (a.size() != want) TRIG_FAIL("", "", global.qualified_name(), " expects ", want, " arguments, got ", a.size());
  if (!a[0].is(PickleValue::Kind::Tensor)) TRIG_FAIL("", "", global.qualified_name(), " expects a tensor, got ", a[0].type_name());
  return a[0];
}

PickleValue ordered_dict(const PickleValue&, const PickleValue& args, const PickleValue&) {
  if (!args.as_tuple().empty()) TRIG_FAIL("", "", "collections.OrderedDict with constructor arguments is not supported");
  return PickleValue::dict();
}

GlobalTable checkpoint_globals() {
  GlobalTable g;
  g["collections.OrderedDict"] = ordered_dict;
  g["torch._utils._rebuild_tensor_v2"] = rebuild_tensor_v2;
  g["torch._utils._rebuild_tensor_v3"] = rebuild_tensor_v3;
  g["torch._utils._rebuild_parameter"] = rebuild_parameter;
  g["torch._utils._rebuild_parameter_with_state"] = rebuild_parameter;
  // LibTorch's pickler tags typed containers; the tag carries no data.
  g["torch.jit._pickle.restore_type_tag"] = first_arg_handler();
  for (const char* name : {"build_intlist", "build_doublelist", "build_boollist", "build_tensorlist"}) {
    g[std::string("torch.jit._pickle.") + name] = first_arg_handler();
  }
  for (const auto& s : kStorageTypes) g[s.name] = nullptr;  // referenced in persistent ids only
  for (const auto& d : kDtypeGlobals) g[d.name] = nullptr;
  return g;
}

// LibTorch's zip reader allocates a member's declared uncompressed size before inflating it. Before it
// runs, every central-directory entry must be stored with equal sizes (torch.save's layout) or, if
// compressed, declare at most kMaxReadFileBytes and no more than deflate's 1032:1 ratio, and no
// member may declare more stored bytes than the file has. libzip reads the directory, Zip64 sizes
// included (large checkpoints use them).
void check_zip_members(const MappedFile& map, const std::string& file) {
  zip_error_t error;
  zip_error_init(&error);
  const auto fail = [&](const char* what) {
    const std::string reason = zip_error_strerror(&error);
    zip_error_fini(&error);
    TRIG_FAIL(file, "", "invalid or corrupt zip archive: ", what, ": ", reason);
  };
  zip_source_t* source = zip_source_buffer_create(map.data(), map.size(), /*freep=*/0, &error);
  if (source == nullptr) fail("cannot read it");
  zip_t* archive = zip_open_from_source(source, ZIP_RDONLY, &error);
  if (archive == nullptr) {
    zip_source_free(source);
    fail("its central directory");
  }
  zip_error_fini(&error);
  const std::unique_ptr<zip_t, int (*)(zip_t*)> closer(archive, zip_close);  // frees the source too
  const zip_int64_t entries = zip_get_num_entries(archive, 0);
  for (zip_int64_t e = 0; e < entries; ++e) {
    zip_stat_t st;
    zip_stat_init(&st);
    if (zip_stat_index(archive, static_cast<zip_uint64_t>(e), 0, &st) != 0) continue;
    constexpr zip_uint64_t kNeed = ZIP_STAT_SIZE | ZIP_STAT_COMP_SIZE | ZIP_STAT_COMP_METHOD;
    if ((st.valid & kNeed) != kNeed) continue;
    const std::string name = (st.valid & ZIP_STAT_NAME) && st.name != nullptr ? st.name : "entry " + std::to_string(e);
    const uint64_t packed = st.comp_size, unpacked = st.size;
    if (st.comp_method == ZIP_CM_STORE) {
      TRIG_CHECK(packed == unpacked, file, name, "stored zip member declares ", unpacked, " bytes but holds ", packed);
    } else {
      TRIG_CHECK(unpacked <= kMaxReadFileBytes && unpacked <= 1032 * packed + 1024, file, name,
                 "compressed zip member declares ", unpacked, " bytes from ", packed, " (more than ",
                 kMaxReadFileBytes >> 20, " MiB or deflate's 1032:1 ratio)");
    }
    TRIG_CHECK(packed <= map.size(), file, name, "zip member declares ", packed, " stored bytes, more than the file's ",
               map.size());
  }
}

}  // namespace

TorchCheckpoint TorchCheckpoint::open(const std::filesystem::path& path) {
  TorchCheckpoint ck;
  ck.path_ = path.string();
  const std::string& file = ck.path_;
  auto map = std::make_shared<const MappedFile>(path);
  if (map->size() == 0) TRIG_FAIL(file, "", "empty file, not a PyTorch checkpoint");
  if (map->size() >= 2 && map->data()[0] == 0x80 && map->data()[1] <= 5) {
    TRIG_FAIL(file, "", "legacy (pre-1.6, non-zip) torch.save format is not supported; re-save it with a recent PyTorch");
  }
  if (map->size() < 4 || std::memcmp(map->data(), "PK\x03\x04", 4) != 0) {
    TRIG_FAIL(file, "", "not a zip archive (a torch.save checkpoint starts with 'PK')");
  }

  check_zip_members(*map, file);
  std::unique_ptr<ser::PyTorchStreamReader> reader;
  try {
    reader = std::make_unique<ser::PyTorchStreamReader>(std::make_shared<MappedReadAdapter>(map));
    ck.records_ = reader->getAllRecords();
  } catch (const c10::Error& e) {
    TRIG_FAIL(file, "", "invalid or corrupt zip archive: ", c10_message(e));
  } catch (const std::exception& e) {
    TRIG_FAIL(file, "", "invalid or corrupt zip archive: ", e.what());
  }

  auto get_record = [&](const std::string& name) -> std::tuple<at::DataPtr, size_t> {
    try {
      return reader->getRecord(name);
    } catch (const c10::Error& e) {
      TRIG_FAIL(file, name, "cannot read record: ", c10_message(e));
    } catch (const std::exception& e) {
      TRIG_FAIL(file, name, "cannot read record: ", e.what());
    }
  };
  auto has_record = [&](const std::string& name) {
    try {
      return reader->hasRecord(name);
    } catch (const c10::Error& e) {
      TRIG_FAIL(file, name, "cannot look up record: ", c10_message(e));
    }
  };

  if (!has_record("data.pkl")) {
    if (has_record("constants.pkl") || has_record("bytecode.pkl")) {
      TRIG_FAIL(file, "", "is a TorchScript archive (torch.jit.save), not a torch.save checkpoint");
    }
    TRIG_FAIL(file, "", "zip archive has no data.pkl record: not a torch.save checkpoint");
  }
  if (has_record("byteorder")) {
    auto [ptr, size] = get_record("byteorder");
    const std::string order(static_cast<const char*>(ptr.get()), size);
    if (order != "little") TRIG_FAIL(file, "byteorder", "byte order '", order.substr(0, 16), "' is not supported (only little-endian)");
  }

  // Storages by key: tensors naming the same key share one at::Storage, as in Python.
  std::map<std::string, PickleValue> storages;
  UnpickleOptions options;
  options.globals = checkpoint_globals();
  options.persistent_load = [&](const PickleValue& pid) -> PickleValue {
    if (!pid.is(PickleValue::Kind::Tuple)) TRIG_FAIL("", "", "persistent id must be a tuple");
    const auto& t = pid.as_tuple();
    if (t.size() != 5 || !t[0].is(PickleValue::Kind::String) || t[0].as_string() != "storage") {
      TRIG_FAIL("", "", "persistent id must be ('storage', storage_type, key, location, numel)");
    }
    if (!t[1].is(PickleValue::Kind::Global)) TRIG_FAIL("", "", "storage type must be a torch storage class, got ", t[1].type_name());
    if (!t[2].is(PickleValue::Kind::String)) TRIG_FAIL("", "", "storage key must be a string, got ", t[2].type_name());
    if (!t[3].is(PickleValue::Kind::String)) TRIG_FAIL("", "", "storage location must be a string, got ", t[3].type_name());
    if (!t[4].is(PickleValue::Kind::Int) || t[4].as_int() < 0) TRIG_FAIL("", "", "storage numel must be a non-negative int");
    const at::ScalarType dtype = lookup(kStorageTypes, std::size(kStorageTypes), t[1].qualified_name(), "storage type");
    const std::string& key = t[2].as_string();
    const int64_t numel = t[4].as_int();
    const auto found = storages.find(key);
    if (found != storages.end()) {
      if (found->second.storage_dtype() != dtype) {
        TRIG_FAIL("", "", "storage '", key, "' is used with two element types (", found->second.storage_dtype(), " and ", dtype, ")");
      }
      return found->second;
    }
    const std::string record = "data/" + key;
    if (!has_record(record)) TRIG_FAIL("", "", "names storage '", key, "' but the archive has no record ", record, " (missing storage)");
    auto [ptr, size] = get_record(record);
    uint64_t want = 0;
    if (__builtin_mul_overflow(static_cast<uint64_t>(numel), c10::elementSize(dtype), &want) || want != size) {
      TRIG_FAIL("", "", "storage '", key, "' should hold ", numel, " elements of ", dtype, " but record ", record, " has ",
                size, " bytes");
    }
    c10::Storage storage(c10::Storage::use_byte_size_t(), size, std::move(ptr), nullptr, false);
    PickleValue v = PickleValue::storage(std::move(storage), dtype, key);
    storages.emplace(key, v);
    return v;
  };

  auto [pkl, pkl_size] = get_record("data.pkl");
  ck.root_ = unpickle(pkl.get(), pkl_size, options, file + ":data.pkl");
  return ck;
}

namespace {

void flatten(const PickleValue& dict, const std::string& prefix, NamedTensors& out,
             std::unordered_set<std::string>& names, std::size_t& budget, const std::string& file) {
  for (const auto& [k, v] : dict.as_dict()) {
    if (budget-- == 0) TRIG_FAIL(file, prefix, "state dict is too large or too deeply shared");
    if (!k.is(PickleValue::Kind::String)) TRIG_FAIL(file, prefix, "state dict key must be a string, got ", k.type_name(), " ", k.repr(60));
    const std::string name = prefix.empty() ? k.as_string() : prefix + "." + k.as_string();
    if (v.is(PickleValue::Kind::Tensor)) {
      if (!names.insert(name).second) TRIG_FAIL(file, name, "two state dict entries flatten to the same name");
      out.emplace_back(name, v.as_tensor());
    } else if (v.is(PickleValue::Kind::Dict)) {
      flatten(v, name, out, names, budget, file);
    } else {
      TRIG_FAIL(file, name, "state dict entry is not a tensor but ", v.type_name(), " ", v.repr(60));
    }
  }
}

}  // namespace

NamedTensors state_dict_from_pickle(const PickleValue& root, const std::string& key, const std::string& file) {
  const PickleValue* sd = &root;
  if (!key.empty()) {
    if (!root.is(PickleValue::Kind::Dict)) TRIG_FAIL(file, key, "checkpoint root is ", root.type_name(), ", not a dict with this key");
    sd = root.find(key);
    if (sd == nullptr) {
      std::string keys;
      std::size_t n = 0;
      for (const auto& [k, v] : root.as_dict()) {
        if (n++ == 12) {
          keys += ", ...";
          break;
        }
        keys += (keys.empty() ? "" : ", ") + k.repr(40);
      }
      TRIG_FAIL(file, key, "no such key in the checkpoint (root keys: ", keys.empty() ? "none" : keys, ")");
    }
  } else if (root.is(PickleValue::Kind::Dict)) {
    for (const char* wrapper : {"model", "state_dict", "module"}) {
      const PickleValue* v = root.find(wrapper);
      if (v != nullptr && v->is(PickleValue::Kind::Dict)) {
        sd = v;
        break;
      }
    }
  }
  if (!sd->is(PickleValue::Kind::Dict)) TRIG_FAIL(file, key, "state dict must be a dict of tensors, got ", sd->type_name());
  NamedTensors out;
  std::unordered_set<std::string> names;
  std::size_t budget = std::size_t{1} << 26;
  flatten(*sd, "", out, names, budget, file);
  if (out.empty()) TRIG_FAIL(file, key, "state dict holds no tensors");
  return out;
}

NamedTensors load_state_dict(const std::filesystem::path& path, const std::string& key) {
  const TorchCheckpoint ck = TorchCheckpoint::open(path);
  return state_dict_from_pickle(ck.root(), key, ck.path());
}

}  // namespace trig::io
