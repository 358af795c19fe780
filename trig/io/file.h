#pragma once
// Whole-file access for the parsers in trig/io: a read-only memory map, a plain read, and an atomic
// write (write a temp file in the same folder, fsync, rename over the target, fsync the folder), so
// that a crash never leaves a half-written checkpoint or weight file behind (DESIGN §7).
// Every failure is a trig::Error naming the file.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <string_view>

namespace trig::io {

// A whole regular file mapped into memory (MAP_PRIVATE). The pages are copy-on-write: code that
// writes through a tensor viewing the mapping changes its private copy, never the file, and does not
// fault. An empty file maps to data() == nullptr, size() == 0. Move-only; unmaps on destruction.
// (If another process truncates the file while it is mapped, reads past the new end raise SIGBUS —
// the usual mmap caveat.)
class MappedFile {
 public:
  MappedFile() = default;
  // Errors: file not found, permission denied, is a directory, not a regular file, mmap failure.
  explicit MappedFile(const std::filesystem::path& path);
  ~MappedFile();
  MappedFile(MappedFile&& other) noexcept;
  MappedFile& operator=(MappedFile&& other) noexcept;
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;

  const std::uint8_t* data() const { return data_; }
  std::size_t size() const { return size_; }
  const std::string& path() const { return path_; }

 private:
  void reset() noexcept;
  std::uint8_t* data_ = nullptr;
  std::size_t size_ = 0;
  std::string path_;
};

// The largest file read whole into memory (configs, JSON, images, pickles); bigger inputs (nuScenes
// tables, Waymo segments) are memory-mapped. docs/reliability.md.
constexpr std::size_t kMaxReadFileBytes = std::size_t{1} << 30;

// The whole file as bytes. Same errors as MappedFile, plus read errors and files over kMaxReadFileBytes.
std::string read_file(const std::filesystem::path& path);

// Receives the bytes of a file being written, in order; throws trig::Error on a write error.
using ByteSink = std::function<void(const void* data, std::size_t size)>;

// Writes `path` atomically: the bytes go to "<path>.tmp.<pid>" in the same folder, which is fsynced
// and renamed over `path`, then the folder is fsynced. On any failure (including an exception thrown
// by `produce`) the temp file is removed, the old `path` is left untouched, and the error is thrown
// (a trig::Error as-is; any other std::exception wrapped in a trig::Error naming the file).
void write_file_atomic(const std::filesystem::path& path, const std::function<void(const ByteSink&)>& produce);
void write_file_atomic(const std::filesystem::path& path, std::string_view bytes);
// fsyncs a folder so that renames and creations inside it are durable; errors name `context` (or
// the folder).
void fsync_directory(const std::filesystem::path& folder, const std::string& context = "");

}  // namespace trig::io
