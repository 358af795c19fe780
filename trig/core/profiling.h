#pragma once
// Instrumentation (not model code): where time goes, per stage of loading and per part of a forward
// or training step.
//
// StageTimer: where loading time goes, per stage, summed over all threads (trig_bench loader prints it as
// ms/view). Off by default: a StageTimer then costs one relaxed atomic load.
//
//   { trig::StageTimer t(trig::Stage::kDecode); ...decode... }
//
// PartProfiler: where a forward or training step spends its time and how fast each part computes (docs/benchmarks.md).
//
// The model marks its parts with TRIG_PART("dino") scopes (ATen user-scope RecordFunctions, free when
// nothing listens). While a PartProfiler lives it sums, per part, the wall time spent inside the scope
// (exclusive of nested parts) and, with count_flops, the floating-point operations of every matrix
// product, convolution and attention call made inside it, counted from the operands' shapes:
//   mm / addmm / bmm / baddbmm       2·M·K·N (per batch)
//   convolution                      2·N·C_out·H_out·W_out·(C_in/groups)·k_h·k_w (transposed: over the input)
//   convolution_backward             the forward count per requested gradient (input, weight)
//   scaled_dot_product_attention     2·L·S·(E + E_v) per batch·head; the CPU flash backward 2.5× that
// A call nested in a counted call (addmm inside a fused op, bmm inside SDPA's math path) is not counted
// again. Element-wise work (norms, GELU, softmax outside SDPA, interpolation) is not counted: it is time
// without FLOPs, which is what lowers a part's rate. Parts nested in an open part are reported under
// "outer/inner". The backward pass is split the same way: an autograd node run inside a part (the
// step's "backward") counts under "backward/<the part its forward ran in>", found by the node's
// sequence number, so "backward/depth_head" is the depth head's backward; nodes of work outside every
// part (the loss) and AccumulateGrad stay in "backward". Those node parts take their enclosing part's
// resident peak (reading /proc per node would cost more than the nodes).
//
// Memory: on entry to a part the process's resident high-water mark is reset (Linux: "5" written to
// /proc/self/clear_refs) and read back (VmHWM) on exit, so peak_rss_mb is the most resident memory the
// process held while the part ran (nested parts included; what earlier parts left alive counts too).
#include <ATen/record_function.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

// Marks the rest of the enclosing block as one part of the model; `name` is a string literal.
#define TRIG_PART(name) RECORD_USER_SCOPE("trig::" name)

namespace trig {

// --- StageTimer ---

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

// --- PartProfiler ---

struct PartStats {
  double seconds = 0;  // wall time inside the part, nested parts excluded
  double flops = 0;    // counted operations (0 unless count_flops)
  double kernel_seconds = 0;  // wall time inside the counted calls (count_flops); the rest of `seconds`
                              // is element-wise work, copies and dispatch
  int64_t calls = 0;   // times the part was entered
  double peak_rss_mb = 0;  // max over calls of the process's resident peak inside the part; 0 = unknown
};

class PartProfiler {
 public:
  // Only one profiler may be alive at a time (it registers process-wide callbacks).
  explicit PartProfiler(bool count_flops);
  ~PartProfiler();
  PartProfiler(const PartProfiler&) = delete;
  PartProfiler& operator=(const PartProfiler&) = delete;

  // Part path -> stats; operations outside every part are under "".
  std::map<std::string, PartStats> parts() const;
  // With count_flops: wall time and calls of every outermost operator on the model's threads (an ATen
  // op, or an autograd node in the backward pass), keyed "part:operator" (part "" = outside every
  // part). What the per-part time is made of, for comparing with torch.profiler on the Python side.
  std::map<std::string, PartStats> ops() const;
  void reset();
  // Whether this kernel lets the resident high-water mark be reset (else peak_rss_mb stays 0).
  static bool tracks_peak_rss();

 private:
  std::vector<uint64_t> handles_;
};

}  // namespace trig
