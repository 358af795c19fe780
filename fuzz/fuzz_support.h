#pragma once
// What the fuzz targets share (fuzz/README.md): a scratch folder per process, inputs written as files
// for the parsers that take a path, private copies of minimal valid folder layouts (fuzz/layouts/)
// for the formats that are a folder, and checksum fix-ups that let mutated bytes get past integrity
// checks to the code behind them.
//
// A trig::Error is the normal outcome of a bad input (run() drops it). Anything else — a crash, a
// sanitizer report, any other exception escaping LLVMFuzzerTestOneInput, a time-out, an allocation
// beyond -malloc_limit_mb — is a finding, and so is a failed TRIG_FUZZ_ASSERT.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "trig/core/error.h"

namespace trig::fuzz {

namespace fs = std::filesystem;

inline std::string_view as_view(const uint8_t* data, size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

// Runs `fn`; a trig::Error is what malformed input should give, and is dropped.
template <class Fn>
void run(Fn&& fn) {
  try {
    fn();
  } catch (const trig::Error&) {
  }
}

// A property of a parser's result that must hold does not: prints and aborts (libFuzzer then saves
// the input as a crash).
[[noreturn]] void invariant_failed(const char* condition, const std::string& detail);

// A fresh folder for this process under $TMPDIR (trig_fuzz_XXXXXX), removed at exit.
const fs::path& scratch_dir();

// Writes `bytes` to `path`, replacing it.
void write_file(const fs::path& path, std::string_view bytes);
// Writes `bytes` to scratch_dir()/name and returns that path.
fs::path write_input(const std::string& name, std::string_view bytes);

// A copy of `bytes` in a heap block of exactly that size: AddressSanitizer reports any read past its
// end (a std::string may hold spare capacity there).
class ExactBuffer {
 public:
  explicit ExactBuffer(std::string_view bytes);
  const uint8_t* data() const { return data_.get(); }
  size_t size() const { return size_; }
  std::string_view view() const { return as_view(data(), size()); }

 private:
  size_t size_;
  std::unique_ptr<uint8_t[]> data_;
};

// The checkout the targets were built from: $TRIG_FUZZ_SOURCE_DIR, else the folder CMake saw.
fs::path source_dir();
// source_dir()/fuzz/layouts/<name>: a minimal valid folder of one format.
fs::path layout_source(const std::string& name);

// A private copy of a folder (made once, in the scratch folder). with_file() puts an input in place
// of one of its files for one call, so that the rest of the folder stays valid.
class Layout {
 public:
  explicit Layout(const fs::path& source);
  const fs::path& dir() const { return dir_; }
  fs::path operator/(const std::string& relative) const { return dir_ / relative; }

  // Writes `bytes` as the file `relative` (which need not exist in the layout), runs `fn`, then puts
  // the original file back (or removes the new one).
  template <class Fn>
  void with_file(const std::string& relative, std::string_view bytes, Fn&& fn) {
    const std::optional<std::string>& original = original_of(relative);
    write_file(dir_ / relative, bytes);
    struct Restore {
      const Layout& layout;
      const std::string& relative;
      const std::optional<std::string>& original;
      ~Restore() { layout.restore(relative, original); }
    } restore{*this, relative, original};
    fn();
  }

 private:
  const std::optional<std::string>& original_of(const std::string& relative);
  void restore(const std::string& relative, const std::optional<std::string>& original) const;

  fs::path dir_;
  std::map<std::string, std::optional<std::string>> originals_;
};

// Checksum fix-ups, in place, for the inputs whose checksums would stop nearly every mutation:
//   PNG: the CRC-32 of every complete chunk;
//   ZIP: the CRC-32 of every stored (uncompressed) member, in the central directory and the local
//        header or data descriptor (zip64 sizes and offsets understood); other members are left alone.
// Bytes that are not of the format, or cut short, are left as they are.
void fix_png_crcs(std::string& png);
void fix_zip_crcs(std::string& zip);

// A ZIP archive of stored members, in this order (what np.savez and, uncompressed, torch.save write).
std::string stored_zip(const std::vector<std::pair<std::string, std::string>>& members);

}  // namespace trig::fuzz

// Aborts with the condition and a message (trig::detail::cat of the arguments) unless `cond` holds.
#define TRIG_FUZZ_ASSERT(cond, ...)                                                      \
  do {                                                                                   \
    if (!(cond)) ::trig::fuzz::invariant_failed(#cond, ::trig::detail::cat(__VA_ARGS__)); \
  } while (0)
