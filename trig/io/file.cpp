#include "trig/io/file.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <exception>

#include "trig/core/error.h"

namespace trig::io {
namespace {

std::string errno_text(int err) { return std::strerror(err); }

// Opens a regular file for reading and returns its fd and size; errors name the file and the cause.
int open_regular_file(const std::string& path, std::size_t& size) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    if (err == ENOENT) TRIG_FAIL(path, "", "file not found");
    if (err == EACCES) TRIG_FAIL(path, "", "permission denied (file is unreadable)");
    TRIG_FAIL(path, "", "cannot open file: ", errno_text(err));
  }
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    const int err = errno;
    ::close(fd);
    TRIG_FAIL(path, "", "cannot stat file: ", errno_text(err));
  }
  if (S_ISDIR(st.st_mode)) {
    ::close(fd);
    TRIG_FAIL(path, "", "is a directory, not a file");
  }
  if (!S_ISREG(st.st_mode)) {
    ::close(fd);
    TRIG_FAIL(path, "", "is not a regular file");
  }
  size = static_cast<std::size_t>(st.st_size);
  return fd;
}

void write_all(int fd, const std::string& path, const void* data, std::size_t size) {
  const char* p = static_cast<const char*>(data);
  while (size > 0) {
    const ssize_t n = ::write(fd, p, size);
    if (n < 0) {
      if (errno == EINTR) continue;
      TRIG_FAIL(path, "", "write failed: ", errno_text(errno));
    }
    p += n;
    size -= static_cast<std::size_t>(n);
  }
}

}  // namespace

MappedFile::MappedFile(const std::filesystem::path& path) : path_(path.string()) {
  std::size_t size = 0;
  const int fd = open_regular_file(path_, size);
  if (size == 0) {
    ::close(fd);
    return;
  }
  // PROT_WRITE + MAP_PRIVATE: tensors viewing the map may be written (copy-on-write) without a
  // fault; MAP_NORESERVE avoids charging the whole file against the commit limit.
  void* p = ::mmap(nullptr, size, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_NORESERVE, fd, 0);
  const int err = errno;
  ::close(fd);
  if (p == MAP_FAILED) TRIG_FAIL(path_, "", "cannot memory-map file: ", errno_text(err));
  data_ = static_cast<std::uint8_t*>(p);
  size_ = size;
}

MappedFile::~MappedFile() { reset(); }

MappedFile::MappedFile(MappedFile&& other) noexcept
    : data_(other.data_), size_(other.size_), path_(std::move(other.path_)) {
  other.data_ = nullptr;
  other.size_ = 0;
}

MappedFile& MappedFile::operator=(MappedFile&& other) noexcept {
  if (this != &other) {
    reset();
    data_ = other.data_;
    size_ = other.size_;
    path_ = std::move(other.path_);
    other.data_ = nullptr;
    other.size_ = 0;
  }
  return *this;
}

void MappedFile::reset() noexcept {
  if (data_ != nullptr) ::munmap(data_, size_);
  data_ = nullptr;
  size_ = 0;
}

std::string read_file(const std::filesystem::path& path) {
  const std::string name = path.string();
  std::size_t size = 0;
  const int fd = open_regular_file(name, size);
  std::string out;
  try {
    TRIG_CHECK(size <= kMaxReadFileBytes, name, "", "is ", size, " bytes; files read whole are limited to ",
               kMaxReadFileBytes >> 20, " MiB");
    out.resize(size);
    std::size_t got = 0;
    while (got < size) {
      const ssize_t n = ::read(fd, out.data() + got, size - got);
      if (n < 0) {
        if (errno == EINTR) continue;
        TRIG_FAIL(name, "", "read failed: ", errno_text(errno));
      }
      if (n == 0) TRIG_FAIL(name, "", "file shrank while being read (", got, " of ", size, " bytes)");
      got += static_cast<std::size_t>(n);
    }
  } catch (...) {
    ::close(fd);
    throw;
  }
  ::close(fd);
  return out;
}

void write_file_atomic(const std::filesystem::path& path, const std::function<void(const ByteSink&)>& produce) {
  const std::string name = path.string();
  std::filesystem::path folder = path.parent_path();
  if (folder.empty()) folder = ".";
  std::error_code ec;
  if (!std::filesystem::is_directory(folder, ec)) {
    TRIG_FAIL(name, "", "cannot write: folder ", folder.string(), " does not exist");
  }
  if (std::filesystem::is_directory(path, ec)) TRIG_FAIL(name, "", "cannot write: is a directory");

  const std::string tmp = name + ".tmp." + std::to_string(::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
  if (fd < 0) TRIG_FAIL(name, "", "cannot create temp file ", tmp, ": ", errno_text(errno));
  bool fd_open = true;
  try {
    produce([&](const void* data, std::size_t size) { write_all(fd, name, data, size); });
    if (::fsync(fd) != 0) TRIG_FAIL(name, "", "fsync failed: ", errno_text(errno));
    fd_open = false;
    if (::close(fd) != 0) TRIG_FAIL(name, "", "close failed: ", errno_text(errno));
    if (::rename(tmp.c_str(), name.c_str()) != 0) TRIG_FAIL(name, "", "rename from temp file failed: ", errno_text(errno));
  } catch (...) {
    if (fd_open) ::close(fd);
    ::unlink(tmp.c_str());
    try {
      throw;
    } catch (const trig::Error&) {
      throw;
    } catch (const std::exception& e) {
      TRIG_FAIL(name, "", "write failed: ", e.what());
    }
  }
  // Make the rename itself durable. The data is already safe; a failure here is still reported.
  fsync_directory(folder, name);
}

void fsync_directory(const std::filesystem::path& folder, const std::string& context) {
  const std::string name = context.empty() ? folder.string() : context;
  const int dir_fd = ::open(folder.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir_fd < 0) TRIG_FAIL(name, "", "cannot open folder for fsync: ", errno_text(errno));
  const int rc = ::fsync(dir_fd);
  const int err = errno;
  ::close(dir_fd);
  if (rc != 0 && err != EINVAL) TRIG_FAIL(name, "", "fsync of folder failed: ", errno_text(err));
}

void write_file_atomic(const std::filesystem::path& path, std::string_view bytes) {
  write_file_atomic(path, [&](const ByteSink& sink) { sink(bytes.data(), bytes.size()); });
}

}  // namespace trig::io
