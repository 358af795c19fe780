#include "trig/core/stage_timer.h"

namespace trig {
namespace detail {
std::atomic<bool> stage_timing_on{false};
std::array<std::atomic<int64_t>, static_cast<size_t>(Stage::kCount)> stage_nanoseconds{};
}  // namespace detail

const char* stage_name(Stage stage) {
  switch (stage) {
    case Stage::kRead: return "read";
    case Stage::kDecode: return "decode";
    case Stage::kUndistort: return "undistort";
    case Stage::kResize: return "resize";
    case Stage::kDepth: return "depth";
    default: return "?";
  }
}

void enable_stage_timing(bool on) { detail::stage_timing_on.store(on, std::memory_order_relaxed); }

std::array<double, static_cast<size_t>(Stage::kCount)> stage_seconds() {
  std::array<double, static_cast<size_t>(Stage::kCount)> out{};
  for (size_t i = 0; i < out.size(); ++i) out[i] = detail::stage_nanoseconds[i].load(std::memory_order_relaxed) * 1e-9;
  return out;
}

void reset_stage_timing() {
  for (auto& ns : detail::stage_nanoseconds) ns.store(0, std::memory_order_relaxed);
}

}  // namespace trig
