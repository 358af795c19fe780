#pragma once
// Where loading time goes, per stage, summed over all threads (trig_bench loader prints it as
// ms/view). Off by default: a StageTimer then costs one relaxed atomic load.
//
//   { trig::StageTimer t(trig::Stage::kDecode); ...decode... }

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>

namespace trig {

enum class Stage : int { kRead, kDecode, kUndistort, kResize, kDepth, kCount };
const char* stage_name(Stage stage);

namespace detail {
extern std::atomic<bool> stage_timing_on;
extern std::array<std::atomic<int64_t>, static_cast<size_t>(Stage::kCount)> stage_nanoseconds;
}  // namespace detail

void enable_stage_timing(bool on);
// Seconds spent per stage since the last reset, summed over threads.
std::array<double, static_cast<size_t>(Stage::kCount)> stage_seconds();
void reset_stage_timing();

class StageTimer {
 public:
  explicit StageTimer(Stage stage) : stage_(stage), on_(detail::stage_timing_on.load(std::memory_order_relaxed)) {
    if (on_) start_ = std::chrono::steady_clock::now();
  }
  ~StageTimer() {
    if (!on_) return;
    const auto ns = std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - start_).count();
    detail::stage_nanoseconds[static_cast<size_t>(stage_)].fetch_add(ns, std::memory_order_relaxed);
  }
  StageTimer(const StageTimer&) = delete;
  StageTimer& operator=(const StageTimer&) = delete;

 private:
  Stage stage_;
  bool on_;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace trig
