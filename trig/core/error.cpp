#include "trig/core/error.h"

namespace trig {
namespace {
std::string format_error(const std::string& file, const std::string& field, const std::string& reason) {
  std::string out;
  if (!file.empty()) out += file;
  if (!field.empty()) out += (out.empty() ? "" : ": ") + field;
  if (!out.empty()) out += ": ";
  return out + reason;
}
}  // namespace

Error::Error(std::string file, std::string field, std::string reason)
    : std::runtime_error(format_error(file, field, reason)),
      file_(std::move(file)),
      field_(std::move(field)),
      reason_(std::move(reason)) {}

}  // namespace trig
