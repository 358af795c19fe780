#pragma once
// trig::Error: the one exception type for config, data and I/O problems. It carries where the
// problem is (a file, and a field/key inside it) and what is wrong, so tools can print one clear line.
// Tensor-shape checks inside modules use TORCH_CHECK instead (DESIGN §4.4).

#include <sstream>
#include <stdexcept>
#include <string>

namespace trig {

class Error : public std::runtime_error {
 public:
  // `file` may be empty (no file involved); `field` may be empty (the whole file is at fault). A field
  // over 256 characters or a reason over 1024 keeps its head and tail ("[... N characters left out ...]").
  Error(std::string file, std::string field, std::string reason);

  const std::string& file() const { return file_; }
  const std::string& field() const { return field_; }
  const std::string& reason() const { return reason_; }

 private:
  std::string file_, field_, reason_;
};

namespace detail {
// Streams all arguments into one string: TRIG_CHECK(x, "got ", n, " cameras").
template <class... Args>
std::string cat(const Args&... args) {
  std::ostringstream os;
  (os << ... << args);
  return os.str();
}
}  // namespace detail

}  // namespace trig

// Throws trig::Error(file, field, message...) unless `cond` holds.
#define TRIG_CHECK(cond, file, field, ...)                                     \
  do {                                                                         \
    if (!(cond)) {                                                             \
      throw ::trig::Error((file), (field), ::trig::detail::cat(__VA_ARGS__));  \
    }                                                                          \
  } while (0)

#define TRIG_FAIL(file, field, ...) \
  throw ::trig::Error((file), (field), ::trig::detail::cat(__VA_ARGS__))
