#include "trig/core/error.h"

namespace trig {
namespace {
// Messages quote text from files (a CSV cell, a .npy header, a token); a hostile file must not make one
// line of output megabytes long. Longer fields and reasons keep their head and tail.
constexpr size_t kMaxFieldChars = 256;
constexpr size_t kMaxReasonChars = 1024;

std::string clip(std::string text, size_t max) {
  if (text.size() <= max) return text;
  const size_t keep = max / 2;
  const size_t cut = text.size() - 2 * keep;
  return text.substr(0, keep) + " [... " + std::to_string(cut) + " characters left out ...] " +
         text.substr(text.size() - keep);
}

std::string format_error(const std::string& file, const std::string& field, const std::string& reason) {
  std::string out;
  if (!file.empty()) out += file;
  if (!field.empty()) out += (out.empty() ? "" : ": ") + field;
  if (!out.empty()) out += ": ";
  return out + reason;
}
}  // namespace

Error::Error(std::string file, std::string field, std::string reason)
    : std::runtime_error(format_error(file, clip(field, kMaxFieldChars), clip(reason, kMaxReasonChars))),
      file_(std::move(file)),
      field_(clip(std::move(field), kMaxFieldChars)),
      reason_(clip(std::move(reason), kMaxReasonChars)) {}

}  // namespace trig
