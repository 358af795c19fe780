#include "trig/io/stream_files.h"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <utility>
#include <vector>

#include "trig/core/error.h"

namespace trig::io {

std::string frame_file(int64_t frame, const std::string& suffix) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06lld", static_cast<long long>(frame));
  return buf + suffix;
}
namespace {

// Wide enough for any count a 64-bit file can hold; padded with spaces, which every PLY reader
// skips between the words of a header line.
constexpr int kCountWidth = 20;

std::FILE* open_for_writing(const std::filesystem::path& path) {
  if (path.has_parent_path()) {
    std::error_code ec;
    std::filesystem::create_directories(path.parent_path(), ec);
    TRIG_CHECK(!ec, path.string(), "create", "cannot create the folder: ", ec.message());
  }
  std::FILE* f = std::fopen(path.c_str(), "wb");
  TRIG_CHECK(f != nullptr, path.string(), "open", "cannot open for writing: ", std::strerror(errno));
  return f;
}

void write_all(std::FILE* f, const void* data, size_t size, const std::filesystem::path& path) {
  TRIG_CHECK(size == 0 || std::fwrite(data, 1, size, f) == size, path.string(), "write", "write failed: ",
             std::strerror(errno));
}

void flush(std::FILE* f, const std::filesystem::path& path) {
  TRIG_CHECK(std::fflush(f) == 0, path.string(), "write", "flush failed: ", std::strerror(errno));
}

}  // namespace

AppendFile::AppendFile(const std::filesystem::path& path, std::string_view header) : file_(open_for_writing(path)), path_(path) {
  append(header);
}

AppendFile::~AppendFile() {
  if (file_) std::fclose(file_);
}

AppendFile::AppendFile(AppendFile&& other) noexcept
    : file_(std::exchange(other.file_, nullptr)), path_(std::move(other.path_)) {}

AppendFile& AppendFile::operator=(AppendFile&& other) noexcept {
  if (this != &other) {
    if (file_) std::fclose(file_);
    file_ = std::exchange(other.file_, nullptr);
    path_ = std::move(other.path_);
  }
  return *this;
}

void AppendFile::append(std::string_view text) {
  TRIG_CHECK(file_ != nullptr, path_.string(), "write", "the file is not open");
  write_all(file_, text.data(), text.size(), path_);
  flush(file_, path_);
}

PlyAppender::PlyAppender(const std::filesystem::path& path) : file_(open_for_writing(path)), path_(path) {
  const std::string head = "ply\nformat binary_little_endian 1.0\nelement vertex ";
  count_offset_ = static_cast<long>(head.size());
  const std::string header = head + std::string(kCountWidth - 1, ' ') + "0" +
                             "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\n"
                             "property uchar green\nproperty uchar blue\nend_header\n";
  write_all(file_, header.data(), header.size(), path_);
  flush(file_, path_);
}

PlyAppender::~PlyAppender() {
  if (file_) std::fclose(file_);
}

PlyAppender::PlyAppender(PlyAppender&& other) noexcept
    : file_(std::exchange(other.file_, nullptr)),
      path_(std::move(other.path_)),
      count_(other.count_),
      count_offset_(other.count_offset_) {}

PlyAppender& PlyAppender::operator=(PlyAppender&& other) noexcept {
  if (this != &other) {
    if (file_) std::fclose(file_);
    file_ = std::exchange(other.file_, nullptr);
    path_ = std::move(other.path_);
    count_ = other.count_;
    count_offset_ = other.count_offset_;
  }
  return *this;
}

void PlyAppender::append(const at::Tensor& points, const at::Tensor& colors) {
  TRIG_CHECK(file_ != nullptr, path_.string(), "write", "the file is not open");
  TRIG_CHECK(points.dim() == 2 && points.size(1) == 3, path_.string(), "points", "expected [N,3], got ", points.sizes());
  const auto p = points.to(at::kCPU, at::kFloat).contiguous();
  const int64_t n = p.size(0);
  const at::Tensor c = colors.defined() ? colors.to(at::kCPU, at::kByte).contiguous()
                                        : at::full({n, 3}, 200, at::TensorOptions().dtype(at::kByte));
  TRIG_CHECK(c.sizes() == p.sizes(), path_.string(), "colors", "expected [N,3] like the points, got ", c.sizes());
  if (n == 0) return;
  std::vector<char> body(static_cast<size_t>(n) * 15);
  const float* pp = p.data_ptr<float>();
  const uint8_t* cp = c.data_ptr<uint8_t>();
  for (int64_t i = 0; i < n; ++i) {
    std::memcpy(&body[i * 15], pp + 3 * i, 12);
    std::memcpy(&body[i * 15 + 12], cp + 3 * i, 3);
  }
  TRIG_CHECK(std::fseek(file_, 0, SEEK_END) == 0, path_.string(), "write", "seek failed: ", std::strerror(errno));
  write_all(file_, body.data(), body.size(), path_);
  flush(file_, path_);
  count_ += n;
  char field[kCountWidth + 1];
  std::snprintf(field, sizeof(field), "%*lld", kCountWidth, static_cast<long long>(count_));
  TRIG_CHECK(std::fseek(file_, count_offset_, SEEK_SET) == 0, path_.string(), "write", "seek failed: ",
             std::strerror(errno));
  write_all(file_, field, kCountWidth, path_);
  flush(file_, path_);
}

}  // namespace trig::io
