#include "fuzz/fuzz_support.h"

#include <ATen/Parallel.h>
#include <fcntl.h>
#include <opencv2/core/utility.hpp>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>

#include "trig/core/log.h"
#include "trig/io/file.h"

#ifndef TRIG_FUZZ_SOURCE_DIR
#define TRIG_FUZZ_SOURCE_DIR "."
#endif

// Once per process, before the first input: one thread everywhere (a finding must replay the same
// way, and libFuzzer's -jobs/-workers give the parallelism), and no log output unless asked for.
extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** /*argv*/) {
  at::set_num_threads(1);
  cv::setNumThreads(0);
  trig::LogOptions log;
  const char* level = std::getenv("TRIG_FUZZ_LOG");
  log.level = level != nullptr && *level != '\0' ? level : "off";
  trig::init_logging(log);
  return 0;
}

// PyTorchStreamReader leaks miniz's state when its constructor throws on a corrupt archive (a few
// hundred bytes per file, LibTorch's bug; see tests/io/torch_checkpoint_test.cpp). LibTorch is not
// instrumented, so its frames end the allocation stacks and only the module can be matched.
extern "C" const char* __lsan_default_suppressions() { return "leak:libtorch_cpu.so\n"; }

namespace trig::fuzz {
namespace {

uint32_t load_le16(const std::string& s, uint64_t at) {
  return static_cast<uint32_t>(static_cast<uint8_t>(s[at])) | static_cast<uint32_t>(static_cast<uint8_t>(s[at + 1])) << 8;
}
uint32_t load_le32(const std::string& s, uint64_t at) { return load_le16(s, at) | load_le16(s, at + 2) << 16; }
uint64_t load_le64(const std::string& s, uint64_t at) {
  return static_cast<uint64_t>(load_le32(s, at)) | static_cast<uint64_t>(load_le32(s, at + 4)) << 32;
}
uint32_t load_be32(const std::string& s, uint64_t at) {
  uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v = v << 8 | static_cast<uint8_t>(s[at + i]);
  return v;
}
void store_le32(std::string& s, uint64_t at, uint32_t v) {
  for (int i = 0; i < 4; ++i) s[at + i] = static_cast<char>(v >> (8 * i) & 0xff);
}
void store_be32(std::string& s, uint64_t at, uint32_t v) {
  for (int i = 0; i < 4; ++i) s[at + i] = static_cast<char>(v >> (8 * (3 - i)) & 0xff);
}
void put16(std::string& s, uint32_t v) {
  s += static_cast<char>(v & 0xff);
  s += static_cast<char>(v >> 8 & 0xff);
}
void put32(std::string& s, uint32_t v) {
  put16(s, v & 0xffff);
  put16(s, v >> 16);
}

// zlib's CRC-32 of any length (crc32() takes at most 4 GiB - 1 at a time).
uint32_t crc32_of(const char* data, uint64_t size) {
  uLong crc = crc32(0L, Z_NULL, 0);
  while (size > 0) {
    const auto n = static_cast<uInt>(std::min<uint64_t>(size, std::numeric_limits<uInt>::max()));
    crc = crc32(crc, reinterpret_cast<const Bytef*>(data), n);
    data += n;
    size -= n;
  }
  return static_cast<uint32_t>(crc);
}

// The scratch folder's path for the exit handler: a plain array, still intact when it runs (a static
// fs::path may already be destroyed by then).
char g_scratch[4096];
void remove_scratch() {
  std::error_code ec;
  fs::remove_all(g_scratch, ec);
}

}  // namespace

void invariant_failed(const char* condition, const std::string& detail) {
  std::fprintf(stderr, "trig fuzz: invariant violated: %s\n  %s\n", condition, detail.c_str());
  std::fflush(stderr);
  std::abort();
}

const fs::path& scratch_dir() {
  static const fs::path dir = [] {
    std::string pattern = (fs::temp_directory_path() / "trig_fuzz_XXXXXX").string();
    if (::mkdtemp(pattern.data()) == nullptr) {
      std::fprintf(stderr, "trig fuzz: cannot create a scratch folder %s: %s\n", pattern.c_str(), std::strerror(errno));
      std::abort();
    }
    std::snprintf(g_scratch, sizeof(g_scratch), "%s", pattern.c_str());
    std::atexit(remove_scratch);
    return fs::path(pattern);
  }();
  return dir;
}

void write_file(const fs::path& path, std::string_view bytes) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) {
    std::fprintf(stderr, "trig fuzz: cannot write %s: %s\n", path.c_str(), std::strerror(errno));
    std::abort();
  }
  const char* p = bytes.data();
  size_t left = bytes.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      std::fprintf(stderr, "trig fuzz: write to %s failed: %s\n", path.c_str(), std::strerror(errno));
      std::abort();
    }
    p += n;
    left -= static_cast<size_t>(n);
  }
  ::close(fd);
}

fs::path write_input(const std::string& name, std::string_view bytes) {
  const fs::path path = scratch_dir() / name;
  write_file(path, bytes);
  return path;
}

ExactBuffer::ExactBuffer(std::string_view bytes) : size_(bytes.size()), data_(new uint8_t[bytes.size()]) {
  if (size_ > 0) std::memcpy(data_.get(), bytes.data(), size_);
}

fs::path source_dir() {
  const char* env = std::getenv("TRIG_FUZZ_SOURCE_DIR");
  return env != nullptr && *env != '\0' ? fs::path(env) : fs::path(TRIG_FUZZ_SOURCE_DIR);
}

fs::path layout_source(const std::string& name) { return source_dir() / "fuzz" / "layouts" / name; }

Layout::Layout(const fs::path& source) {
  std::error_code ec;
  if (!fs::is_directory(source, ec)) {
    std::fprintf(stderr, "trig fuzz: layout folder %s not found (set TRIG_FUZZ_SOURCE_DIR to the checkout)\n",
                 source.c_str());
    std::abort();
  }
  static int count = 0;
  dir_ = scratch_dir() / ("layout_" + std::to_string(count++) + "_" + source.filename().string());
  fs::copy(source, dir_, fs::copy_options::recursive);
}

const std::optional<std::string>& Layout::original_of(const std::string& relative) {
  const auto it = originals_.find(relative);
  if (it != originals_.end()) return it->second;
  std::optional<std::string> original;
  std::error_code ec;
  if (fs::is_regular_file(dir_ / relative, ec)) original = io::read_file(dir_ / relative);
  return originals_.emplace(relative, std::move(original)).first->second;
}

void Layout::restore(const std::string& relative, const std::optional<std::string>& original) const {
  if (original) {
    write_file(dir_ / relative, *original);
  } else {
    std::error_code ec;
    fs::remove(dir_ / relative, ec);
  }
}

void fix_png_crcs(std::string& png) {
  if (png.size() < 8 || png.compare(0, 8, "\x89PNG\r\n\x1a\n", 8) != 0) return;
  uint64_t pos = 8;
  // Chunk: length (big-endian), type, data, CRC-32 of type + data.
  while (png.size() - pos >= 12) {
    const uint64_t length = load_be32(png, pos);
    if (length > png.size() - pos - 12) break;
    store_be32(png, pos + 8 + length, crc32_of(png.data() + pos + 4, length + 4));
    pos += 12 + length;
  }
}

void fix_zip_crcs(std::string& zip) {
  const uint64_t n = zip.size();
  if (n < 22) return;
  // End of central directory record: the last signature within the final 64 KiB + 22 bytes.
  uint64_t eocd = n;
  const uint64_t lowest = n > 65557 ? n - 65557 : 0;
  for (uint64_t i = n - 22 + 1; i-- > lowest;) {
    if (load_le32(zip, i) == 0x06054b50) {
      eocd = i;
      break;
    }
  }
  if (eocd == n) return;
  uint64_t entries = load_le16(zip, eocd + 10), cd = load_le32(zip, eocd + 16);
  if ((entries == 0xffff || cd == 0xffffffff) && eocd >= 20 && load_le32(zip, eocd - 20) == 0x07064b50) {
    const uint64_t z = load_le64(zip, eocd - 20 + 8);  // the zip64 end of central directory record
    if (z < n && n - z >= 56 && load_le32(zip, z) == 0x06064b50) {
      entries = load_le64(zip, z + 32);
      cd = load_le64(zip, z + 48);
    }
  }
  uint64_t pos = cd;
  for (uint64_t e = 0; e < entries && pos < n && n - pos >= 46 && load_le32(zip, pos) == 0x02014b50; ++e) {
    const uint32_t flags = load_le16(zip, pos + 8), method = load_le16(zip, pos + 10);
    uint64_t csize = load_le32(zip, pos + 20), usize = load_le32(zip, pos + 24), local = load_le32(zip, pos + 42);
    const uint64_t name_len = load_le16(zip, pos + 28), extra_len = load_le16(zip, pos + 30),
                   comment_len = load_le16(zip, pos + 32);
    const uint64_t next = pos + 46 + name_len + extra_len + comment_len;
    if (next > n) break;
    // Zip64 extended information: the 64-bit values of the fields that hold 0xffffffff, in order.
    for (uint64_t x = pos + 46 + name_len, end = x + extra_len; end - x >= 4;) {
      const uint32_t id = load_le16(zip, x), len = load_le16(zip, x + 2);
      if (len > end - x - 4) break;
      if (id == 0x0001) {
        uint64_t f = x + 4;
        const uint64_t fend = f + len;
        for (uint64_t* field : {&usize, &csize, &local}) {
          if (*field == 0xffffffff && fend - f >= 8) {
            *field = load_le64(zip, f);
            f += 8;
          }
        }
      }
      x += 4 + len;
    }
    if (method == 0 && csize == usize && local < n && n - local >= 30 && load_le32(zip, local) == 0x04034b50) {
      const uint64_t data = local + 30 + load_le16(zip, local + 26) + load_le16(zip, local + 28);
      if (data <= n && csize <= n - data) {
        const uint32_t crc = crc32_of(zip.data() + data, csize);
        store_le32(zip, pos + 16, crc);
        if ((flags & 8) == 0) {
          store_le32(zip, local + 14, crc);
        } else if (n - data - csize >= 8 && load_le32(zip, data + csize) == 0x08074b50) {
          store_le32(zip, data + csize + 4, crc);  // data descriptor with its signature
        } else if (n - data - csize >= 4) {
          store_le32(zip, data + csize, crc);
        }
      }
    }
    pos = next;
  }
}

std::string stored_zip(const std::vector<std::pair<std::string, std::string>>& members) {
  std::string out, central;
  for (const auto& [name, data] : members) {
    const uint32_t crc = crc32_of(data.data(), data.size());
    const auto offset = static_cast<uint32_t>(out.size()), size = static_cast<uint32_t>(data.size());
    const auto name_len = static_cast<uint32_t>(name.size());
    put32(out, 0x04034b50);
    put16(out, 20);      // version needed
    put16(out, 0);       // flags
    put16(out, 0);       // stored
    put16(out, 0);       // time
    put16(out, 0x21);    // date: 1980-01-01
    put32(out, crc);
    put32(out, size);
    put32(out, size);
    put16(out, name_len);
    put16(out, 0);       // extra length
    out += name;
    out += data;
    put32(central, 0x02014b50);
    put16(central, 20);  // version made by
    put16(central, 20);
    put16(central, 0);
    put16(central, 0);
    put16(central, 0);
    put16(central, 0x21);
    put32(central, crc);
    put32(central, size);
    put32(central, size);
    put16(central, name_len);
    put16(central, 0);   // extra length
    put16(central, 0);   // comment length
    put16(central, 0);   // disk
    put16(central, 0);   // internal attributes
    put32(central, 0);   // external attributes
    put32(central, offset);
    central += name;
  }
  const auto cd_offset = static_cast<uint32_t>(out.size());
  const auto count = static_cast<uint32_t>(members.size());
  out += central;
  put32(out, 0x06054b50);
  put16(out, 0);
  put16(out, 0);
  put16(out, count);
  put16(out, count);
  put32(out, static_cast<uint32_t>(central.size()));
  put32(out, cd_offset);
  put16(out, 0);
  return out;
}

}  // namespace trig::fuzz
