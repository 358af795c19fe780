#pragma once
// Files written while a long run goes on (trig/infer's drive writers): each call leaves the file
// complete and readable up to what was written so far, so a run killed mid-drive loses only the
// timestamp in flight.
//  - AppendFile: a text file grown line by line (TUM trajectories, JSON Lines), flushed to the kernel
//    on every append.
//  - PlyAppender: a binary PLY (the format of io::write_ply) whose vertex count is rewritten in place
//    after every batch: the header keeps a fixed-width count field, so it never moves.
// Every failure is a trig::Error naming the file.

#include <ATen/ATen.h>

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <string_view>

namespace trig::io {

// "000123" + suffix: the per-timestamp file name of the streamed and per-clip outputs.
std::string frame_file(int64_t frame, const std::string& suffix);

class AppendFile {
 public:
  AppendFile() = default;
  // Creates (truncates) `path` and writes `header` (may be empty).
  AppendFile(const std::filesystem::path& path, std::string_view header = {});
  ~AppendFile();
  AppendFile(AppendFile&& other) noexcept;
  AppendFile& operator=(AppendFile&& other) noexcept;
  AppendFile(const AppendFile&) = delete;
  AppendFile& operator=(const AppendFile&) = delete;

  void append(std::string_view text);  // written and flushed
  bool is_open() const { return file_ != nullptr; }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::FILE* file_ = nullptr;
  std::filesystem::path path_;
};

class PlyAppender {
 public:
  PlyAppender() = default;
  explicit PlyAppender(const std::filesystem::path& path);  // an empty cloud, readable at once
  ~PlyAppender();
  PlyAppender(PlyAppender&& other) noexcept;
  PlyAppender& operator=(PlyAppender&& other) noexcept;
  PlyAppender(const PlyAppender&) = delete;
  PlyAppender& operator=(const PlyAppender&) = delete;

  // points [N,3] (any float dtype), colors [N,3] uint8 (or undefined: grey). The vertices are
  // written first, then the header's count, each flushed.
  void append(const at::Tensor& points, const at::Tensor& colors = {});
  int64_t vertices() const { return count_; }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::FILE* file_ = nullptr;
  std::filesystem::path path_;
  int64_t count_ = 0;
  long count_offset_ = 0;  // byte offset of the count field in the header
};

}  // namespace trig::io
