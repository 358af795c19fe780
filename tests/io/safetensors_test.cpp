// safetensors reader/writer and the file helpers (MappedFile, read_file, write_file_atomic).
#include "trig/io/safetensors.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cstring>
#include <nlohmann/json.hpp>

#include "tests/support/shared_data.h"
#include "trig/core/error.h"
#include "trig/io/file.h"

namespace trig::io {
namespace {

using test::ScratchDir;
using test::read_bytes;
using test::write_bytes;

using test::expect_error;

bool bytes_equal(const at::Tensor& a, const at::Tensor& b) {
  if (a.scalar_type() != b.scalar_type() || a.sizes() != b.sizes()) return false;
  const at::Tensor ca = a.contiguous(), cb = b.contiguous();
  return ca.nbytes() == cb.nbytes() && std::memcmp(ca.data_ptr(), cb.data_ptr(), ca.nbytes()) == 0;
}

// A safetensors file from a header JSON text and a data region.
std::string make_file(const std::string& header, const std::string& data) {
  std::string out(8, '\0');
  const std::uint64_t n = header.size();
  std::memcpy(out.data(), &n, 8);
  return out + header + data;
}

// ---- file helpers ------------------------------------------------------------------------------

TEST(File, MapAndReadFile) {
  ScratchDir dir;
  const auto p = dir / "a.bin";
  write_bytes(p, std::string("hello\0world", 11));
  MappedFile m(p);
  ASSERT_EQ(m.size(), 11u);
  EXPECT_EQ(std::string(reinterpret_cast<const char*>(m.data()), m.size()), std::string("hello\0world", 11));
  MappedFile moved = std::move(m);
  EXPECT_EQ(moved.size(), 11u);
  EXPECT_EQ(m.size(), 0u);  // NOLINT(bugprone-use-after-move): moved-from is empty by contract
  EXPECT_EQ(read_file(p), std::string("hello\0world", 11));

  write_bytes(dir / "empty", "");
  MappedFile e(dir / "empty");
  EXPECT_EQ(e.size(), 0u);
  EXPECT_EQ(e.data(), nullptr);
}

TEST(File, ErrorsNameTheFile) {
  ScratchDir dir;
  const std::string missing = (dir / "missing.bin").string();
  expect_error([&] { MappedFile m(missing); }, missing, "not found");
  expect_error([&] { read_file(missing); }, missing, "not found");
  expect_error([&] { MappedFile m(dir.path()); }, dir.path().string(), "directory");
  expect_error([&] { read_file(dir.path()); }, dir.path().string(), "directory");
  if (::geteuid() != 0) {  // root reads everything
    const auto p = dir / "locked.bin";
    write_bytes(p, "x");
    ::chmod(p.c_str(), 0);
    expect_error([&] { read_file(p); }, p.string(), "permission");
  }
}

TEST(File, WriteAtomicReplacesAndCleansUp) {
  ScratchDir dir;
  const auto p = dir / "out.bin";
  write_file_atomic(p, "first");
  EXPECT_EQ(read_bytes(p), "first");
  write_file_atomic(p, [](const ByteSink& sink) {
    sink("sec", 3);
    sink("ond", 3);
  });
  EXPECT_EQ(read_bytes(p), "second");
  // A failing producer leaves the old file and no temp file behind.
  EXPECT_THROW(write_file_atomic(p,
                                 [](const ByteSink& sink) {
                                   sink("partial", 7);
                                   throw std::runtime_error("producer failed");
                                 }),
               trig::Error);
  EXPECT_EQ(read_bytes(p), "second");
  std::size_t files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir.path())) {
    ++files;
    EXPECT_EQ(entry.path().filename(), "out.bin");
  }
  EXPECT_EQ(files, 1u);
  const std::string nowhere = (dir / "no_such_folder" / "x.bin").string();
  expect_error([&] { write_file_atomic(nowhere, "x"); }, nowhere, "does not exist");
  expect_error([&] { write_file_atomic(dir.path(), "x"); }, dir.path().string(), "directory");
}

// ---- round trips -------------------------------------------------------------------------------

TEST(Safetensors, RoundTripEveryDtypeBitEqual) {
  ScratchDir dir;
  const auto p = dir / "all.safetensors";
  NamedTensors in;
  const at::ScalarType types[] = {at::kDouble, at::kFloat, at::kHalf, at::kBFloat16, at::kLong,
                                  at::kInt,    at::kShort, at::kChar, at::kByte,     at::kBool};
  at::manual_seed(7);
  for (at::ScalarType t : types) {
    at::Tensor v;
    if (t == at::kBool) {
      v = at::randint(0, 2, {3, 5}).to(at::kBool);
    } else {
      // Random bit patterns (NaNs and denormals included) viewed as the dtype.
      const int64_t item = static_cast<int64_t>(c10::elementSize(t));
      v = at::randint(0, 256, {3, 5 * item}, at::kByte).view(t);
    }
    in.emplace_back(std::string("t_") + c10::toString(t), v);
  }
  // A non-contiguous input is written contiguous.
  in.emplace_back("transposed", at::arange(12, at::kFloat).view({3, 4}).t());
  save_safetensors(p, in);

  const SafetensorsFile f = SafetensorsFile::open(p);
  ASSERT_EQ(f.keys().size(), in.size());
  for (std::size_t i = 0; i < in.size(); ++i) {
    EXPECT_EQ(f.keys()[i], in[i].first);  // file order = write order
    const at::Tensor got = f.tensor(in[i].first);
    EXPECT_TRUE(bytes_equal(got, in[i].second)) << in[i].first;
    EXPECT_EQ(f.info(in[i].first).dtype, in[i].second.scalar_type());
    EXPECT_EQ(f.info(in[i].first).bytes(), static_cast<std::uint64_t>(in[i].second.nbytes()));
  }
  const NamedTensors all = f.load_all();
  ASSERT_EQ(all.size(), in.size());
  EXPECT_TRUE(at::equal(all.back().second, in.back().second));
}

TEST(Safetensors, MetadataZeroElementScalarAndPadding) {
  ScratchDir dir;
  const auto p = dir / "m.safetensors";
  const std::map<std::string, std::string> meta = {{"format", "pt"}, {"note", "ünïcode \"quoted\""}};
  save_safetensors(p,
                   {{"empty", at::zeros({0, 3}, at::kFloat)},
                    {"scalar", at::scalar_tensor(3.5, at::kDouble)},
                    {"odd", at::ones({3}, at::kHalf)},  // 6 bytes: the next tensor is unaligned
                    {"after", at::arange(5, at::kFloat)}},
                   meta);
  const std::string raw = read_bytes(p);
  std::uint64_t n = 0;
  std::memcpy(&n, raw.data(), 8);
  EXPECT_EQ(n % 8, 0u) << "header must be padded to a multiple of 8";
  EXPECT_EQ(raw[8 + n - 1] == ' ' || raw[8 + n - 1] == '}', true);

  const SafetensorsFile f = SafetensorsFile::open(p);
  EXPECT_EQ(f.metadata(), meta);
  EXPECT_EQ(f.tensor("empty").sizes(), (std::vector<int64_t>{0, 3}));
  const at::Tensor s = f.tensor("scalar");
  EXPECT_EQ(s.dim(), 0);
  EXPECT_EQ(s.item<double>(), 3.5);
  EXPECT_TRUE(at::equal(f.tensor("after"), at::arange(5, at::kFloat)));
  EXPECT_TRUE(f.has("odd"));
  EXPECT_FALSE(f.has("missing"));
}

TEST(Safetensors, TensorsOutliveTheFileObjectAndWritesStayPrivate) {
  ScratchDir dir;
  const auto p = dir / "v.safetensors";
  save_safetensors(p, {{"w", at::arange(16, at::kFloat)}});
  at::Tensor t;
  {
    const SafetensorsFile f = SafetensorsFile::open(p);
    t = f.tensor("w");
  }
  EXPECT_TRUE(at::equal(t, at::arange(16, at::kFloat)));
  t.mul_(2);  // copy-on-write map: the file keeps its values
  EXPECT_TRUE(at::equal(SafetensorsFile::open(p).tensor("w"), at::arange(16, at::kFloat)));
}

TEST(Safetensors, UnknownNameSuggestsClosestKey) {
  ScratchDir dir;
  const auto p = dir / "k.safetensors";
  save_safetensors(p, {{"encoder.weight", at::ones({2})}, {"decoder.bias", at::ones({2})}});
  const SafetensorsFile f = SafetensorsFile::open(p);
  expect_error([&] { f.tensor("encoder.weigth"); }, p.string(), "encoder.weight");
  expect_error([&] { f.info("nothing"); }, p.string(), "no such tensor");
}

TEST(Safetensors, WriterRejectsBadInput) {
  ScratchDir dir;
  const std::string p = (dir / "bad.safetensors").string();
  expect_error([&] { save_safetensors(p, {{"a", at::ones({1})}, {"a", at::ones({1})}}); }, p, "duplicate");
  expect_error([&] { save_safetensors(p, {{"__metadata__", at::ones({1})}}); }, p, "reserved");
  expect_error([&] { save_safetensors(p, {{"c", at::ones({1}, at::kComplexFloat)}}); }, p, "cannot be stored");
  expect_error([&] { save_safetensors(p, {{"u", at::Tensor()}}); }, p, "undefined");
  EXPECT_FALSE(std::filesystem::exists(p));
}

// ---- bad input -------------------------------------------------------------------------------

class SafetensorsBad : public ::testing::Test {
 protected:
  // Writes `bytes` and expects open() to fail naming the file and `word`.
  void expect_bad(const std::string& bytes, const std::string& word) {
    const std::string p = (dir_ / "bad.safetensors").string();
    write_bytes(p, bytes);
    expect_error([&] { SafetensorsFile::open(p); }, p, word);
  }
  ScratchDir dir_;
};

TEST_F(SafetensorsBad, Truncated) {
  const auto good = dir_ / "good.safetensors";
  save_safetensors(good, {{"a", at::arange(8, at::kFloat)}, {"b", at::arange(4, at::kLong)}});
  const std::string raw = read_bytes(good);
  std::uint64_t n = 0;
  std::memcpy(&n, raw.data(), 8);
  expect_bad("", "truncated");
  expect_bad(raw.substr(0, 5), "truncated");
  expect_bad(raw.substr(0, 8 + n / 2), "header length");  // header cut
  expect_bad(raw.substr(0, raw.size() - 4), "out of range");  // data cut
  // Every prefix fails cleanly (never a crash).
  for (std::size_t k = 0; k < raw.size(); ++k) {
    write_bytes(dir_ / "prefix.safetensors", raw.substr(0, k));
    EXPECT_THROW(SafetensorsFile::open(dir_ / "prefix.safetensors"), trig::Error) << k;
  }
}

TEST_F(SafetensorsBad, EveryByteFlipIsAnErrorOrAFile) {
  const auto good = dir_ / "good.safetensors";
  save_safetensors(good, {{"a", at::arange(3, at::kFloat)}, {"m", at::ones({2}, at::kBool)}}, {{"k", "v"}});
  const std::string raw = read_bytes(good);
  std::size_t errors = 0;
  for (std::size_t i = 0; i < raw.size(); ++i) {
    std::string bad = raw;
    bad[i] = static_cast<char>(bad[i] ^ 0x41);
    write_bytes(dir_ / "flip.safetensors", bad);
    try {
      SafetensorsFile::open(dir_ / "flip.safetensors").load_all();
    } catch (const trig::Error&) {
      ++errors;
    } catch (...) {
      ADD_FAILURE() << "non-trig::Error exception for a flipped byte at " << i;
    }
  }
  EXPECT_GT(errors, 20u);
}

TEST_F(SafetensorsBad, HeaderProblems) {
  std::string huge(8, '\0');
  const std::uint64_t big = 1ull << 40;
  std::memcpy(huge.data(), &big, 8);
  expect_bad(huge + "{}", "header length");
  expect_bad(make_file("{not json}", ""), "JSON");
  expect_bad(make_file("{\"a\": " + std::string(5000, '[') + std::string(5000, ']') + "}", ""), "nested");
  expect_bad(make_file("[1, 2, 3]", ""), "JSON object");
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"shape\": [1], \"data_offsets\": [0, 4]}} \x01", std::string(4, '\0')), "JSON");
  expect_bad(make_file("{\"a\": 5}", ""), "must be an object");
  expect_bad(make_file("{\"__metadata__\": {\"k\": 1}}", ""), "strings");
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"shape\": [1], \"data_offsets\": [0, 4]},"
                       " \"a\": {\"dtype\": \"F32\", \"shape\": [1], \"data_offsets\": [4, 8]}}",
                       std::string(8, '\0')),
             "duplicate");
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"dtype\": \"I32\", \"shape\": [1], \"data_offsets\": [0, 4]}}",
                       std::string(4, '\0')),
             "duplicate");
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"shape\": [1]}}", std::string(4, '\0')), "data_offsets");
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"shape\": [1], \"data_offsets\": [0, 4], \"extra\": 1}}",
                       std::string(4, '\0')),
             "unknown field");
}

TEST_F(SafetensorsBad, EntryProblems) {
  const std::string d16(16, '\0');
  expect_bad(make_file("{\"a\": {\"dtype\": \"F8_E4M3\", \"shape\": [16], \"data_offsets\": [0, 16]}}", d16), "F8_E4M3");
  expect_bad(make_file("{\"a\": {\"dtype\": \"Q7\", \"shape\": [16], \"data_offsets\": [0, 16]}}", d16), "unknown or unsupported dtype 'Q7'");
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"shape\": [-4], \"data_offsets\": [0, 16]}}", d16), "non-negative");
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"shape\": [2.5], \"data_offsets\": [0, 16]}}", d16), "non-negative integer");
  // Size mismatch: 4 floats need 16 bytes, offsets span 12.
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"shape\": [4], \"data_offsets\": [0, 12]},"
                       " \"b\": {\"dtype\": \"U8\", \"shape\": [4], \"data_offsets\": [12, 16]}}",
                       d16),
             "size mismatch");
  // Shape product overflowing 2^64.
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"shape\": [4294967296, 4294967296], \"data_offsets\": [0, 16]}}", d16),
             "size mismatch");
  // Offsets out of range, begin > end.
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"shape\": [4], \"data_offsets\": [16, 32]}}", d16), "out of range");
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"shape\": [0], \"data_offsets\": [8, 4]}}", d16), "begin");
  // Overlap: b starts inside a.
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"shape\": [3], \"data_offsets\": [0, 12]},"
                       " \"b\": {\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [8, 16]}}",
                       d16),
             "overlap");
  // Hole between tensors, and unused bytes at the end.
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"shape\": [1], \"data_offsets\": [0, 4]},"
                       " \"b\": {\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [8, 16]}}",
                       d16),
             "hole");
  expect_bad(make_file("{\"a\": {\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [0, 8]}}", d16), "unused bytes");
  // A BOOL byte other than 0/1 is rejected when the tensor is read.
  const std::string p = (dir_ / "bool.safetensors").string();
  write_bytes(p, make_file("{\"m\": {\"dtype\": \"BOOL\", \"shape\": [2], \"data_offsets\": [0, 2]}}", std::string("\x01\x07", 2)));
  const SafetensorsFile f = SafetensorsFile::open(p);
  expect_error([&] { f.tensor("m"); }, p, "BOOL");
}

TEST_F(SafetensorsBad, HandWrittenValidFileIsAccepted) {
  // The control for the cases above: the same shape of file, valid, reads back.
  const std::string p = (dir_ / "ok.safetensors").string();
  float v[3] = {1.f, 2.f, 3.f};
  std::string data(reinterpret_cast<const char*>(v), sizeof v);
  data += std::string("\x05\x06", 2);
  write_bytes(p, make_file("{\"b\": {\"dtype\": \"U8\", \"shape\": [2], \"data_offsets\": [12, 14]},"
                           " \"a\": {\"dtype\": \"F32\", \"shape\": [3], \"data_offsets\": [0, 12]},"
                           " \"z\": {\"dtype\": \"I64\", \"shape\": [0], \"data_offsets\": [14, 14]}}   ",
                           data));
  const SafetensorsFile f = SafetensorsFile::open(p);
  EXPECT_EQ(f.keys(), (std::vector<std::string>{"a", "b", "z"}));  // by offset, not header order
  EXPECT_TRUE(at::equal(f.tensor("a"), at::tensor({1.f, 2.f, 3.f})));
  EXPECT_TRUE(at::equal(f.tensor("b"), at::tensor({5, 6}, at::kByte)));
  EXPECT_EQ(f.tensor("z").numel(), 0);
}

TEST(ParitySafetensors, GoldenWeightsHeader) {
  TRIG_REQUIRE_SHARED(p, "golden/vggt_small/weights.safetensors");
  const SafetensorsFile f = SafetensorsFile::open(p);
  EXPECT_EQ(f.keys().size(), 347u);
  EXPECT_EQ(f.info("aggregator.camera_token").shape, (std::vector<int64_t>{1, 2, 1, 128}));
  EXPECT_EQ(f.info("aggregator.camera_token").dtype, at::kFloat);
  EXPECT_TRUE(f.tensor("aggregator.camera_token").isfinite().all().item<bool>());
}

}  // namespace
}  // namespace trig::io
