// PyTorch zip checkpoints. Files are made here with LibTorch: torch::jit::pickle_save writes the
// same zip layout and pickle program (protocol 2, _rebuild_tensor_v2, ('storage', ...) persistent
// ids) as Python's torch.save; PyTorchStreamWriter writes archives around hand-built data.pkl
// programs for the bad-input cases. (This is the one test TU that includes the heavy JIT headers.)
#include "trig/io/torch_checkpoint.h"

#include <ATen/ATen.h>
#include <caffe2/serialize/inline_container.h>
#include <gtest/gtest.h>
#include <torch/csrc/jit/serialization/pickle.h>

#include <algorithm>
#include <cstring>
#include <map>

#include "tests/support/shared_data.h"
#include "trig/core/error.h"
#include "trig/io/safetensors.h"

// LeakSanitizer (-DTRIG_SANITIZE=ON): when PyTorchStreamReader's constructor throws after miniz
// opened the archive (no or unreadable "version" record), LibTorch never calls mz_zip_reader_end
// and leaks miniz's state (a few hundred bytes per corrupt file). That is LibTorch's bug, hit on
// purpose by the corrupt-zip tests below; LibTorch is uninstrumented (its frames end the stack
// trace), so leaks allocated inside libtorch_cpu are not reported for this binary.
extern "C" const char* __lsan_default_suppressions() { return "leak:libtorch_cpu.so\n"; }

namespace trig::io {
namespace {

using test::ScratchDir;
using test::write_bytes;

using test::expect_error;

c10::impl::GenericDict str_dict() { return c10::impl::GenericDict(c10::StringType::get(), c10::AnyType::get()); }

void pickle_save_to(const std::filesystem::path& path, const c10::IValue& value) {
  const std::vector<char> bytes = torch::jit::pickle_save(value);
  write_bytes(path, std::string(bytes.data(), bytes.size()));
}

const at::Tensor* find(const NamedTensors& sd, const std::string& name) {
  for (const auto& [k, v] : sd) {
    if (k == name) return &v;
  }
  return nullptr;
}

// A tiny pickle assembler for hand-built data.pkl programs.
struct Pk {
  std::string s = "\x80\x02";
  Pk& op(char c) {
    s += c;
    return *this;
  }
  Pk& global(const std::string& module, const std::string& name) {
    s += 'c' + module + '\n' + name + '\n';
    return *this;
  }
  Pk& str(const std::string& v) {
    const auto n = static_cast<std::uint32_t>(v.size());
    s += 'X';
    s.append(reinterpret_cast<const char*>(&n), 4);
    s += v;
    return *this;
  }
  Pk& integer(std::int64_t v) {
    if (v >= 0 && v < 256) {
      s += 'K';
      s += static_cast<char>(v);
    } else {
      s += "\x8a\x08";
      s.append(reinterpret_cast<const char*>(&v), 8);
    }
    return *this;
  }
  Pk& ints(const std::vector<std::int64_t>& v) {
    op('(');
    for (auto x : v) integer(x);
    return op('t');
  }
  Pk& storage(const std::string& type, const std::string& key, std::int64_t numel) {
    op('(').str("storage").global("torch", type).str(key).str("cpu").integer(numel).op('t');
    return op('Q');
  }
  // _rebuild_tensor_v2(storage, offset, size, stride, False, OrderedDict())
  Pk& tensor(const std::string& type, const std::string& key, std::int64_t numel, std::int64_t offset,
             const std::vector<std::int64_t>& size, const std::vector<std::int64_t>& stride) {
    global("torch._utils", "_rebuild_tensor_v2").op('(');
    storage(type, key, numel).integer(offset).ints(size).ints(stride).op('\x89');
    global("collections", "OrderedDict").op(')').op('R');
    return op('t').op('R');
  }
  std::string done() { return s + "."; }
};

// A zip archive ("archive/<name>" records + version) as PyTorchStreamWriter writes it.
std::string make_archive(const std::vector<std::pair<std::string, std::string>>& records) {
  std::string out;
  {
    caffe2::serialize::PyTorchStreamWriter w([&](const void* p, size_t n) {
      out.append(static_cast<const char*>(p), n);
      return n;
    });
    for (const auto& [name, data] : records) w.writeRecord(name, data.data(), data.size());
    w.writeEndOfFile();
  }
  return out;
}

std::string float_bytes(const std::vector<float>& v) {
  return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(float));
}

// ---- files written by torch::pickle_save -------------------------------------------------------

TEST(TorchCheckpoint, NestedModelDictAllDtypes) {
  ScratchDir dir;
  const auto p = dir / "ckpt.pt";
  at::manual_seed(3);
  std::vector<std::pair<std::string, at::Tensor>> want = {
      {"f32", at::randn({2, 3})},
      {"sub.f16", at::randn({4}).to(at::kHalf)},
      {"sub.bf16", at::randn({2, 2}).to(at::kBFloat16)},
      {"sub.deeper.f64", at::randn({3}, at::kDouble)},
      {"i64", at::randint(-1000000, 1000000, {5}, at::kLong)},
      {"i32", at::randint(-1000, 1000, {2}, at::kInt)},
      {"i16", at::randint(-100, 100, {2}, at::kShort)},
      {"i8", at::randint(-100, 100, {2}, at::kChar)},
      {"u8", at::randint(0, 255, {2}, at::kByte)},
      {"bool", at::randint(0, 2, {3}).to(at::kBool)},
      {"scalar", at::scalar_tensor(7.25)},
  };
  auto model = str_dict(), sub = str_dict(), deeper = str_dict();
  deeper.insert("f64", want[3].second);
  sub.insert("f16", want[1].second);
  sub.insert("bf16", want[2].second);
  sub.insert("deeper", deeper);
  model.insert("f32", want[0].second);
  model.insert("sub", sub);
  for (std::size_t i = 4; i < want.size(); ++i) model.insert(want[i].first, want[i].second);
  auto root = str_dict();
  root.insert("model", model);
  pickle_save_to(p, root);

  const TorchCheckpoint ck = TorchCheckpoint::open(p);
  const auto& recs = ck.records();
  EXPECT_NE(std::find(recs.begin(), recs.end(), "data.pkl"), recs.end());
  EXPECT_NE(std::find(recs.begin(), recs.end(), "data/0"), recs.end());
  EXPECT_TRUE(ck.root().is(PickleValue::Kind::Dict));

  const NamedTensors sd = load_state_dict(p);
  ASSERT_EQ(sd.size(), want.size());
  std::vector<std::string> names;
  for (const auto& [k, v] : sd) names.push_back(k);
  EXPECT_EQ(names, (std::vector<std::string>{"f32", "sub.f16", "sub.bf16", "sub.deeper.f64", "i64", "i32", "i16", "i8",
                                             "u8", "bool", "scalar"}));
  for (const auto& [name, t] : want) {
    const at::Tensor* got = find(sd, name);
    ASSERT_NE(got, nullptr) << name;
    EXPECT_EQ(got->scalar_type(), t.scalar_type()) << name;
    EXPECT_EQ(got->sizes(), t.sizes()) << name;
    EXPECT_TRUE(at::equal(*got, t)) << name;
  }
  // Explicit key, same result.
  EXPECT_EQ(load_state_dict(p, "model").size(), want.size());
}

TEST(TorchCheckpoint, ViewsShareOneStorage) {
  ScratchDir dir;
  const auto p = dir / "views.pt";
  const at::Tensor base = at::arange(24, at::kFloat);
  const at::Tensor a = base.narrow(0, 2, 12).view({3, 4});   // offset 2, contiguous
  const at::Tensor b = base.as_strided({3, 2}, {1, 5}, 4);  // offset 4, non-contiguous
  const at::Tensor c = base.view({4, 6}).t();                // transposed
  auto sd = str_dict();
  sd.insert("a", a);
  sd.insert("b", b);
  sd.insert("c", c);
  pickle_save_to(p, sd);

  const NamedTensors got = load_state_dict(p);
  ASSERT_EQ(got.size(), 3u);
  at::Tensor la = *find(got, "a"), lb = *find(got, "b"), lc = *find(got, "c");
  EXPECT_TRUE(at::equal(la, a));
  EXPECT_TRUE(at::equal(lb, b));
  EXPECT_TRUE(at::equal(lc, c));
  EXPECT_EQ(lb.storage_offset(), 4);
  EXPECT_EQ(lb.strides(), (std::vector<int64_t>{1, 5}));
  EXPECT_EQ(la.storage_offset(), 2);
  EXPECT_FALSE(lc.is_contiguous());
  EXPECT_TRUE(la.storage().is_alias_of(lb.storage()));
  EXPECT_TRUE(la.storage().is_alias_of(lc.storage()));
  EXPECT_EQ(la.storage().nbytes(), 24 * sizeof(float));
  // a[0][2] is base[4], which is b[0][0] and c[4][0].
  la[0][2].fill_(100.f);
  EXPECT_EQ(lb[0][0].item<float>(), 100.f);
  EXPECT_EQ(lc[4][0].item<float>(), 100.f);
}

TEST(TorchCheckpoint, StateDictSelection) {
  ScratchDir dir;
  auto sd = str_dict();
  sd.insert("w", at::ones({2}));
  // Root with "state_dict" and a non-tensor entry.
  auto root = str_dict();
  root.insert("epoch", 3);
  root.insert("state_dict", sd);
  const auto p1 = dir / "wrapped.pt";
  pickle_save_to(p1, root);
  EXPECT_EQ(load_state_dict(p1).at(0).first, "w");
  EXPECT_EQ(load_state_dict(p1, "state_dict").size(), 1u);
  expect_error([&] { load_state_dict(p1, "ema"); }, p1.string(), "'state_dict'");  // lists the root keys
  expect_error([&] { load_state_dict(p1, "epoch"); }, p1.string(), "must be a dict");  // an int
  // A flat root is used as is.
  const auto p2 = dir / "flat.pt";
  pickle_save_to(p2, sd);
  EXPECT_EQ(load_state_dict(p2).at(0).first, "w");
  // A non-tensor leaf is named.
  auto bad = str_dict(), inner = str_dict();
  inner.insert("n", 5);
  bad.insert("w", at::ones({1}));
  bad.insert("inner", inner);
  const auto p3 = dir / "leaf.pt";
  pickle_save_to(p3, bad);
  expect_error([&] { load_state_dict(p3); }, p3.string(), "inner.n");
  // Root that is no dict, and a dict with no tensors.
  const auto p4 = dir / "tensor.pt";
  pickle_save_to(p4, at::ones({2}));
  expect_error([&] { load_state_dict(p4); }, p4.string(), "must be a dict");
  const auto p5 = dir / "empty.pt";
  pickle_save_to(p5, str_dict());
  expect_error([&] { load_state_dict(p5); }, p5.string(), "no tensors");
}

// ---- broken containers -------------------------------------------------------------------------

TEST(TorchCheckpoint, CorruptZip) {
  ScratchDir dir;
  auto sd = str_dict();
  sd.insert("w", at::arange(16, at::kFloat));
  const std::vector<char> raw_v = torch::jit::pickle_save(sd);
  const std::string raw(raw_v.data(), raw_v.size());
  const auto p = dir / "bad.pt";
  const std::string f = p.string();

  write_bytes(p, "");
  expect_error([&] { TorchCheckpoint::open(p); }, f, "empty");
  write_bytes(p, "definitely not a zip file");
  expect_error([&] { TorchCheckpoint::open(p); }, f, "not a zip");
  write_bytes(p, raw.substr(0, raw.size() / 2));
  expect_error([&] { TorchCheckpoint::open(p); }, f, "zip");
  // Byte-flipped end-of-central-directory and central-directory signatures.
  for (const char* sig : {"PK\x05\x06", "PK\x01\x02"}) {
    std::string flipped = raw;
    const auto at = flipped.rfind(sig);
    ASSERT_NE(at, std::string::npos);
    flipped[at + 2] = static_cast<char>(flipped[at + 2] ^ 0x5a);
    write_bytes(p, flipped);
    expect_error([&] { TorchCheckpoint::open(p); }, f, "zip");
  }
  // Central-directory sizes are checked before LibTorch allocates a member: a member re-labelled as
  // deflated and declaring 2 GiB, and a stored member whose two sizes differ.
  {
    const auto entry = raw.find("PK\x01\x02");
    ASSERT_NE(entry, std::string::npos);
    const auto put = [](std::string& b, size_t at, uint64_t v, int bytes) {
      for (int i = 0; i < bytes; ++i) b[at + i] = static_cast<char>((v >> (8 * i)) & 0xFF);
    };
    std::string deflated = raw;
    put(deflated, entry + 10, 8, 2);            // method: deflate
    put(deflated, entry + 24, 0x7FFFFFFFu, 4);  // uncompressed size
    write_bytes(p, deflated);
    expect_error([&] { TorchCheckpoint::open(p); }, f, "compressed zip member declares 2147483647 bytes");
    std::string stored = raw;
    const uint64_t packed = static_cast<unsigned char>(raw[entry + 20]) | static_cast<unsigned char>(raw[entry + 21]) << 8;
    put(stored, entry + 24, packed + 1, 4);
    write_bytes(p, stored);
    expect_error([&] { TorchCheckpoint::open(p); }, f, "stored zip member declares");
  }
  // Zip64: the same member with its 32-bit sizes set to 0xFFFFFFFF and the real ones in a Zip64
  // extra field — here 2^40 bytes, stored, more than the file holds: refused before the reader
  // allocates them (the directory walk used to skip such entries).
  {
    const auto entry = raw.find("PK\x01\x02");
    const auto eocd = raw.rfind("PK\x05\x06"), eocd64 = raw.rfind("PK\x06\x06"), locator = raw.rfind("PK\x06\x07");
    ASSERT_NE(entry, std::string::npos);
    ASSERT_NE(eocd64, std::string::npos) << "torch.save archives carry a Zip64 end record";
    ASSERT_NE(locator, std::string::npos);
    const auto put = [](std::string& b, size_t at, uint64_t v, int bytes) {
      for (int i = 0; i < bytes; ++i) b[at + i] = static_cast<char>((v >> (8 * i)) & 0xFF);
    };
    const auto get = [&](size_t at, int bytes) {
      uint64_t v = 0;
      for (int i = bytes - 1; i >= 0; --i) v = v << 8 | static_cast<unsigned char>(raw[at + i]);
      return v;
    };
    const uint64_t name_len = get(entry + 28, 2), extra_len = get(entry + 30, 2);
    ASSERT_EQ(extra_len, 0u);
    std::string extra(20, '\0');
    put(extra, 0, 0x0001, 2);                // Zip64 extended information
    put(extra, 2, 16, 2);                    // its size: uncompressed + compressed
    put(extra, 4, uint64_t{1} << 40, 8);     // uncompressed size
    put(extra, 12, uint64_t{1} << 40, 8);    // compressed size
    std::string big = raw;
    put(big, entry + 20, 0xFFFFFFFFu, 4);
    put(big, entry + 24, 0xFFFFFFFFu, 4);
    put(big, entry + 30, extra.size(), 2);
    big.insert(entry + 46 + name_len, extra);
    // Everything after the insertion moved by 20 bytes; the directory grew by 20.
    const size_t shift = extra.size();
    put(big, eocd + shift + 12, get(eocd + 12, 4) + shift, 4);          // central directory size
    put(big, eocd64 + shift + 40, get(eocd64 + 40, 8) + shift, 8);      // ... in the Zip64 end record
    put(big, locator + shift + 8, get(locator + 8, 8) + shift, 8);      // where the Zip64 end record is
    write_bytes(p, big);
    expect_error([&] { TorchCheckpoint::open(p); }, f, "declares 1099511627776 stored bytes");
  }
  // Legacy (pre-1.6) format: a raw pickle stream.
  write_bytes(p, std::string("\x80\x02\x8a\x0al\xfc\x9c\x46\xf9\x20\x6a\xa8\x50\x19.", 15));
  expect_error([&] { TorchCheckpoint::open(p); }, f, "legacy");
  expect_error([&] { TorchCheckpoint::open(dir / "missing.pt"); }, (dir / "missing.pt").string(), "not found");
  expect_error([&] { TorchCheckpoint::open(dir.path()); }, dir.path().string(), "directory");
  // Every truncation fails cleanly (never a crash or an abort).
  for (std::size_t k = 0; k < raw.size(); k += 7) {
    write_bytes(p, raw.substr(0, k));
    EXPECT_THROW(TorchCheckpoint::open(p), trig::Error) << k;
  }
  write_bytes(p, raw);
  EXPECT_NO_THROW(TorchCheckpoint::open(p));
  // Every single-byte corruption either still loads or is a trig::Error.
  std::size_t errors = 0;
  for (std::size_t i = 0; i < raw.size(); ++i) {
    std::string bad = raw;
    bad[i] = static_cast<char>(bad[i] ^ 0xff);
    write_bytes(p, bad);
    try {
      load_state_dict(p);
    } catch (const trig::Error&) {
      ++errors;
    } catch (...) {
      ADD_FAILURE() << "non-trig::Error exception for a flipped byte at " << i;
    }
  }
  EXPECT_GT(errors, 10u);
}

// ---- hand-built data.pkl programs --------------------------------------------------------------

class CheckpointPickle : public ::testing::Test {
 protected:
  std::string write(const std::vector<std::pair<std::string, std::string>>& records) {
    const auto p = dir_ / "hand.pt";
    write_bytes(p, make_archive(records));
    return p.string();
  }
  ScratchDir dir_;
};

TEST_F(CheckpointPickle, PythonStyleStateDictWithParameterAndMetadata) {
  // OrderedDict() REDUCE, SETITEMS, then BUILD {'_metadata': ...} as Python writes a state dict;
  // one _rebuild_parameter-wrapped tensor, one sharing its storage.
  Pk pk;
  pk.global("collections", "OrderedDict").op(')').op('R').op('(');
  pk.str("layer.weight").global("torch._utils", "_rebuild_parameter").op('(');
  pk.tensor("FloatStorage", "0", 6, 0, {2, 3}, {3, 1}).op('\x88').global("collections", "OrderedDict").op(')').op('R').op('t').op('R');
  pk.str("layer.bias").tensor("FloatStorage", "0", 6, 4, {2}, {1});
  pk.op('u');
  pk.op('}').str("_metadata").global("collections", "OrderedDict").op(')').op('R').op('s').op('b');
  const std::string f = write({{"data.pkl", pk.done()}, {"data/0", float_bytes({0, 1, 2, 3, 4, 5})}, {"byteorder", "little"}});
  const NamedTensors sd = load_state_dict(f);
  ASSERT_EQ(sd.size(), 2u);
  EXPECT_EQ(sd[0].first, "layer.weight");
  EXPECT_TRUE(at::equal(sd[0].second, at::arange(6, at::kFloat).view({2, 3})));
  EXPECT_FALSE(sd[0].second.requires_grad());
  EXPECT_TRUE(at::equal(sd[1].second, at::tensor({4.f, 5.f})));
  EXPECT_TRUE(sd[0].second.storage().is_alias_of(sd[1].second.storage()));
  const TorchCheckpoint ck = TorchCheckpoint::open(f);
  EXPECT_TRUE(ck.root().state().find("_metadata") != nullptr);
}

TEST_F(CheckpointPickle, UntypedStorageAndRebuildTensorV3) {
  Pk pk;
  pk.op('}').str("h").global("torch._utils", "_rebuild_tensor_v3").op('(');
  pk.storage("UntypedStorage", "0", 8).integer(1).ints({2}).ints({1}).op('\x89');
  pk.global("collections", "OrderedDict").op(')').op('R').global("torch", "float16").op('t').op('R').op('s');
  const at::Tensor h = at::tensor({1.f, 2.f, 3.f, 4.f}).to(at::kHalf);
  const std::string f = write({{"data.pkl", pk.done()}, {"data/0", std::string(static_cast<const char*>(h.data_ptr()), 8)}});
  const NamedTensors sd = load_state_dict(f);
  ASSERT_EQ(sd.size(), 1u);
  EXPECT_EQ(sd[0].second.scalar_type(), at::kHalf);
  EXPECT_TRUE(at::equal(sd[0].second, h.narrow(0, 1, 2)));
}

TEST_F(CheckpointPickle, RejectsDangerousOrInconsistentPrograms) {
  const std::string data0 = float_bytes({0, 1, 2, 3});
  {  // os.system via GLOBAL + REDUCE: refused before anything runs.
    Pk pk;
    pk.global("os", "system").str("touch PWNED").op('\x85').op('R');
    const std::string f = write({{"data.pkl", pk.done()}});
    expect_error([&] { load_state_dict(f); }, f, "os.system");
    EXPECT_FALSE(std::filesystem::exists("PWNED"));
  }
  {  // A persistent id naming a storage the archive lacks.
    Pk pk;
    pk.op('}').str("w").tensor("FloatStorage", "7", 4, 0, {4}, {1}).op('s');
    const std::string f = write({{"data.pkl", pk.done()}, {"data/0", data0}});
    expect_error([&] { load_state_dict(f); }, f, "missing storage");
  }
  {  // as_strided beyond the storage: 10 elements of a 4-element storage.
    Pk pk;
    pk.op('}').str("w").tensor("FloatStorage", "0", 4, 0, {10}, {1}).op('s');
    const std::string f = write({{"data.pkl", pk.done()}, {"data/0", data0}});
    expect_error([&] { load_state_dict(f); }, f, "out of storage bounds");
  }
  {  // Offset + strides beyond the storage, and a huge stride that overflows int64.
    Pk pk;
    pk.op('}').str("w").tensor("FloatStorage", "0", 4, 3, {2, 2}, {1, 1}).op('s');
    std::string f = write({{"data.pkl", pk.done()}, {"data/0", data0}});
    expect_error([&] { load_state_dict(f); }, f, "out of storage bounds");
    Pk big;
    big.op('}').str("w").tensor("FloatStorage", "0", 4, 0, {3}, {int64_t{1} << 62}).op('s');
    f = write({{"data.pkl", big.done()}, {"data/0", data0}});
    expect_error([&] { load_state_dict(f); }, f, "out of storage bounds");
  }
  {  // Negative stride.
    Pk pk;
    pk.op('}').str("w").tensor("FloatStorage", "0", 4, 3, {2}, {-1}).op('s');
    const std::string f = write({{"data.pkl", pk.done()}, {"data/0", data0}});
    expect_error([&] { load_state_dict(f); }, f, "negative stride");
  }
  {  // Record size disagrees with the persistent id's numel.
    Pk pk;
    pk.op('}').str("w").tensor("FloatStorage", "0", 8, 0, {4}, {1}).op('s');
    const std::string f = write({{"data.pkl", pk.done()}, {"data/0", data0}});
    expect_error([&] { load_state_dict(f); }, f, "16 bytes");
  }
  {  // One storage key, two element types.
    Pk two;
    two.op('}').str("a").tensor("FloatStorage", "0", 4, 0, {4}, {1}).op('s');
    two.str("b").tensor("IntStorage", "0", 4, 0, {4}, {1}).op('s');
    const std::string f = write({{"data.pkl", two.done()}, {"data/0", data0}});
    expect_error([&] { load_state_dict(f); }, f, "two element types");
  }
  {  // A storage type that is not whitelisted.
    Pk pk;
    pk.op('}').str("w").tensor("ComplexFloatStorage", "0", 2, 0, {2}, {1}).op('s');
    const std::string f = write({{"data.pkl", pk.done()}, {"data/0", data0}});
    expect_error([&] { load_state_dict(f); }, f, "torch.ComplexFloatStorage");
  }
  {  // Truncated data.pkl.
    Pk pk;
    pk.op('}').str("w").tensor("FloatStorage", "0", 4, 0, {4}, {1}).op('s');
    const std::string prog = pk.done();
    const std::string f = write({{"data.pkl", prog.substr(0, prog.size() / 2)}, {"data/0", data0}});
    expect_error([&] { load_state_dict(f); }, f, "truncated");
  }
  {  // No data.pkl; big-endian byte order.
    std::string f = write({{"other.bin", "x"}});
    expect_error([&] { load_state_dict(f); }, f, "data.pkl");
    Pk pk;
    pk.op('}');
    f = write({{"data.pkl", pk.done()}, {"byteorder", "big"}});
    expect_error([&] { load_state_dict(f); }, f, "byte order");
  }
}

// ---- golden parity -------------------------------------------------------------------------------

TEST(ParityCheckpoint, VggtSmallModelPtEqualsSafetensors) {
  TRIG_REQUIRE_SHARED(st_path, "golden/vggt_small/weights.safetensors");
  TRIG_REQUIRE_SHARED(pt_path, "golden/vggt_small/model.pt");
  const NamedTensors st = SafetensorsFile::open(st_path).load_all();
  const NamedTensors pt = load_state_dict(pt_path);
  ASSERT_EQ(st.size(), 347u);
  ASSERT_EQ(pt.size(), 347u);
  std::map<std::string, at::Tensor> by_name(pt.begin(), pt.end());
  ASSERT_EQ(by_name.size(), 347u) << "duplicate names in model.pt";
  for (const auto& [name, t] : st) {
    const auto it = by_name.find(name);
    ASSERT_NE(it, by_name.end()) << name << " is missing from model.pt";
    EXPECT_EQ(it->second.sizes(), t.sizes()) << name;
    EXPECT_EQ(it->second.scalar_type(), t.scalar_type()) << name;
    EXPECT_TRUE(at::equal(it->second, t)) << name;
  }
}

}  // namespace
}  // namespace trig::io
