#include "trig/core/profiling.h"

#include "trig/core/runtime.h"

#include <ATen/SequenceNumber.h>
#include <ATen/core/ivalue.h>
#include <c10/util/Exception.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <memory>
#include <mutex>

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



namespace detail {
// record_inputs.cpp, compiled with NDEBUG as LibTorch is.
c10::ArrayRef<const c10::IValue> record_function_inputs(const at::RecordFunction& fn);
}  // namespace detail
namespace {

using Clock = std::chrono::steady_clock;
constexpr const char* kPrefix = "trig::";
constexpr size_t kPrefixLength = 6;

struct OpenPart {
  std::string path;
  Clock::time_point resumed;
  double peak_rss_mb = 0;  // resident peak seen so far inside the part (nested parts fold in on exit)
  bool rss = false;        // whether this part resets and reads the resident peak
};

// Resets VmHWM to the current resident size; false where the kernel does not allow it.
bool reset_resident_peak() {
  std::FILE* f = std::fopen("/proc/self/clear_refs", "w");
  if (f == nullptr) return false;
  const bool ok = std::fputs("5", f) >= 0;
  return (std::fclose(f) == 0) && ok;
}

// Process-wide: parts open on the thread that runs the model, counted calls on any thread (a worker of
// an intra-op parallel region that dispatches an op still books into the open part).
struct State {
  std::mutex mutex;
  std::vector<OpenPart> open;
  std::map<std::string, PartStats> stats;
  std::map<std::string, PartStats> ops;  // "part:operator"
  // From which autograd sequence number on the forward ran in which part ("" = none): a backward
  // node carries its forward's number, which names the part whose backward it is.
  std::vector<std::pair<int64_t, std::string>> forward_parts;
};
State& state() {
  static State s;
  return s;
}
std::atomic<bool> g_active{false};
std::atomic<bool> g_track_rss{false};
thread_local int t_counted_depth = 0;
thread_local int t_op_depth = 0;

bool is_part(const at::RecordFunction& fn) { return std::strncmp(fn.name(), kPrefix, kPrefixLength) == 0; }

// Opens `name` as a part nested in the one open (caller holds the mutex). track_rss: reset and read
// the resident peak around it (two /proc accesses: fine for a model's few parts, too slow for each of
// a backward pass's thousands of nodes, which take their enclosing part's peak instead).
void open_part(State& s, std::string path, Clock::time_point now, bool track_rss) {
  const bool rss = track_rss && g_track_rss.load();
  if (!s.open.empty()) {
    auto& outer = s.open.back();
    s.stats[outer.path].seconds += std::chrono::duration<double>(now - outer.resumed).count();
    if (rss && outer.rss) outer.peak_rss_mb = std::max(outer.peak_rss_mb, trig::resident_peak_mb());
    path = outer.path + "/" + path;
  }
  ++s.stats[path].calls;
  if (rss) reset_resident_peak();
  s.open.push_back({std::move(path), now, 0.0, rss});
}

void close_part(State& s, Clock::time_point now) {
  if (s.open.empty()) return;  // opened before the profiler started
  auto& part = s.stats[s.open.back().path];
  part.seconds += std::chrono::duration<double>(now - s.open.back().resumed).count();
  double peak = 0;
  if (s.open.back().rss) {
    peak = std::max(s.open.back().peak_rss_mb, trig::resident_peak_mb());
    part.peak_rss_mb = std::max(part.peak_rss_mb, peak);
  }
  s.open.pop_back();
  if (!s.open.empty()) {
    s.open.back().resumed = now;
    s.open.back().peak_rss_mb = std::max(s.open.back().peak_rss_mb, peak);
  }
}

// The part now open, from the next autograd sequence number on (this thread's: the model's).
void mark_forward_part(State& s) {
  const auto next = static_cast<int64_t>(at::sequence_number::peek());
  std::string path = s.open.empty() ? std::string() : s.open.back().path;
  if (!s.forward_parts.empty() && s.forward_parts.back().first == next) {
    s.forward_parts.back().second = std::move(path);
  } else {
    s.forward_parts.emplace_back(next, std::move(path));
  }
}

std::unique_ptr<at::ObserverContext> part_enter(const at::RecordFunction& fn) {
  if (!is_part(fn)) return nullptr;
  auto& s = state();
  const auto now = Clock::now();
  std::lock_guard<std::mutex> lock(s.mutex);
  open_part(s, fn.name() + kPrefixLength, now, /*track_rss=*/true);
  mark_forward_part(s);
  return nullptr;
}

void part_exit(const at::RecordFunction& fn, at::ObserverContext*) {
  if (!is_part(fn)) return;
  auto& s = state();
  const auto now = Clock::now();
  std::lock_guard<std::mutex> lock(s.mutex);
  close_part(s, now);
  mark_forward_part(s);
}

// An autograd node of the backward pass, run inside a part (the step's "backward"): it opens, nested
// there, the part its forward ran in, so that "backward/depth_head" is the depth head's backward, with
// its own time, FLOPs and operators. Nodes of work outside every part (the loss) and nodes without a
// forward (AccumulateGrad) stay in the enclosing part.
struct GradNode : at::ObserverContext {};

std::unique_ptr<at::ObserverContext> grad_enter(const at::RecordFunction& fn) {
  const int64_t seq = fn.seqNr();
  if (seq < 0) return nullptr;
  auto& s = state();
  const auto now = Clock::now();
  std::lock_guard<std::mutex> lock(s.mutex);
  if (s.open.empty()) return nullptr;
  const auto it = std::upper_bound(s.forward_parts.begin(), s.forward_parts.end(), seq,
                                   [](int64_t v, const std::pair<int64_t, std::string>& e) { return v < e.first; });
  if (it == s.forward_parts.begin() || std::prev(it)->second.empty()) return nullptr;
  open_part(s, std::prev(it)->second, now, /*track_rss=*/false);
  return std::make_unique<GradNode>();
}

void grad_exit(const at::RecordFunction&, at::ObserverContext* context) {
  if (context == nullptr) return;
  auto& s = state();
  const auto now = Clock::now();
  std::lock_guard<std::mutex> lock(s.mutex);
  close_part(s, now);
}

// A counted call: its FLOPs are fixed at the start (the boxed operands do not outlive the start
// callback), except a forward convolution's, which needs the output's spatial size.
struct CountedCall : at::ObserverContext {
  bool outer = false;
  Clock::time_point start;
  double flops = 0;
  double per_output_pixel = 0;  // forward convolution: 2·N·|weight|, times the output's spatial size
};

std::vector<int64_t> sizes_of(c10::ArrayRef<const c10::IValue> in, size_t i) {
  if (i >= in.size() || !in[i].isTensor()) return {};
  const auto sizes = in[i].toTensor().sizes();
  return {sizes.begin(), sizes.end()};
}

double product(const std::vector<int64_t>& v, size_t from, size_t to) {
  double p = 1;
  for (size_t i = from; i < to && i < v.size(); ++i) p *= static_cast<double>(v[i]);
  return p;
}

double matmul_flops(const std::vector<int64_t>& a, const std::vector<int64_t>& b) {
  if (a.size() < 2 || b.size() < 2) return 0;
  // [..., M, K] × [..., K, N]: 2·batch·M·K·N.
  return 2.0 * product(a, 0, a.size()) * static_cast<double>(b.back());
}

double attention_flops(const std::vector<int64_t>& q, const std::vector<int64_t>& k, const std::vector<int64_t>& v) {
  if (q.size() < 2 || k.size() < 2 || v.size() < 2) return 0;
  // Q·Kᵀ then P·V: 2·batch·L·S·E + 2·batch·L·S·E_v.
  const double rows = product(q, 0, q.size() - 1), keys = static_cast<double>(k[k.size() - 2]);
  return 2.0 * rows * keys * (static_cast<double>(q.back()) + static_cast<double>(v.back()));
}

bool flag(c10::ArrayRef<const c10::IValue> in, size_t i) { return i < in.size() && in[i].isBool() && in[i].toBool(); }

std::unique_ptr<at::ObserverContext> call_enter(const at::RecordFunction& fn) {
  const std::string_view name = fn.name();
  const auto in = detail::record_function_inputs(fn);  // record_inputs.cpp: the library's layout
  auto call = std::make_unique<CountedCall>();
  if (name == "aten::mm" || name == "aten::bmm") {
    call->flops = matmul_flops(sizes_of(in, 0), sizes_of(in, 1));
  } else if (name == "aten::addmm" || name == "aten::baddbmm") {
    call->flops = matmul_flops(sizes_of(in, 1), sizes_of(in, 2));
  } else if (name == "aten::scaled_dot_product_attention") {
    call->flops = attention_flops(sizes_of(in, 0), sizes_of(in, 1), sizes_of(in, 2));
  } else if (name == "aten::_scaled_dot_product_flash_attention_for_cpu_backward" ||
             name == "aten::_scaled_dot_product_flash_attention_backward" ||
             name == "aten::_scaled_dot_product_efficient_attention_backward") {
    // Recomputes Q·Kᵀ and forms dV, dP, dQ, dK: 2.5× the forward count.
    call->flops = 2.5 * attention_flops(sizes_of(in, 1), sizes_of(in, 2), sizes_of(in, 3));
  } else if (name == "aten::convolution") {
    // (input, weight, bias, stride, padding, dilation, transposed, output_padding, groups)
    const auto x = sizes_of(in, 0), w = sizes_of(in, 1);
    if (x.size() < 3 || w.size() < 3) return nullptr;
    const double n_weight = 2.0 * static_cast<double>(x[0]) * product(w, 0, w.size());
    if (flag(in, 6)) {
      call->flops = n_weight * product(x, 2, x.size());  // every input pixel scatters into C_out/groups·k
    } else {
      call->per_output_pixel = n_weight;
    }
  } else if (name == "trig::winograd_conv3x3") {
    // (input [N, C, H, W], weight [K, C, 3, 3]), stride 1 and padding 1: counted as the direct
    // convolution it replaces, 2·N·|weight|·H·W, so the rate compares with oneDNN's.
    const auto x = sizes_of(in, 0), w = sizes_of(in, 1);
    if (x.size() != 4 || w.size() != 4) return nullptr;
    call->flops = 2.0 * static_cast<double>(x[0]) * product(w, 0, 4) * product(x, 2, 4);
  } else if (name == "aten::convolution_backward") {
    // (grad_output, input, weight, bias_sizes, stride, padding, dilation, transposed, output_padding,
    //  groups, output_mask): the forward count once per requested gradient of input and weight.
    const auto dy = sizes_of(in, 0), x = sizes_of(in, 1), w = sizes_of(in, 2);
    if (dy.size() < 3 || x.size() < 3 || w.size() < 3) return nullptr;
    const double forward = 2.0 * static_cast<double>(x[0]) * product(w, 0, w.size()) *
                           (flag(in, 7) ? product(x, 2, x.size()) : product(dy, 2, dy.size()));
    int grads = 2;
    if (in.size() > 10 && in[10].isBoolList()) {
      const auto mask = in[10].toBoolList();
      grads = (mask.size() > 0 && mask.get(0)) + (mask.size() > 1 && mask.get(1));
    }
    call->flops = forward * grads;
  } else {
    return nullptr;
  }
  call->outer = t_counted_depth++ == 0;
  call->start = Clock::now();
  return call;
}

void call_exit(const at::RecordFunction& fn, at::ObserverContext* context) {
  auto* call = static_cast<CountedCall*>(context);
  if (call == nullptr) return;
  --t_counted_depth;
  if (!call->outer) return;
  const double seconds = std::chrono::duration<double>(Clock::now() - call->start).count();
  double flops = call->flops;
  if (call->per_output_pixel > 0) {
    const auto& out = fn.outputs();
    if (out.empty() || !out[0].isTensor()) return;
    const auto y = out[0].toTensor().sizes();
    double spatial = 1;
    for (size_t i = 2; i < y.size(); ++i) spatial *= static_cast<double>(y[i]);
    flops = call->per_output_pixel * spatial;
  }
  auto& s = state();
  std::lock_guard<std::mutex> lock(s.mutex);
  auto& part = s.stats[s.open.empty() ? std::string() : s.open.back().path];
  part.flops += flops;
  part.kernel_seconds += seconds;
}

// The outermost operator of a thread: its wall time goes to "part:operator".
struct TimedOp : at::ObserverContext {
  Clock::time_point start;
};

// The engine's wrapper record around each node ("autograd::engine::evaluate_function: MmBackward0",
// which carries no sequence number) is not an operator of its own: the node inside it is, so that it
// is booked under its forward's part (grad_enter). The wrapper's gradient accumulation then shows as
// the aten::add calls it makes.
constexpr const char* kEvaluatePrefix = "autograd::engine::evaluate_function: ";
bool is_node_wrapper(const at::RecordFunction& fn) {
  return std::strncmp(fn.name(), kEvaluatePrefix, std::strlen(kEvaluatePrefix)) == 0;
}

std::unique_ptr<at::ObserverContext> op_enter(const at::RecordFunction& fn) {
  if (is_node_wrapper(fn)) return nullptr;
  if (t_op_depth++ != 0) return nullptr;
  auto op = std::make_unique<TimedOp>();
  op->start = Clock::now();
  return op;
}

void op_exit(const at::RecordFunction& fn, at::ObserverContext* context) {
  if (is_node_wrapper(fn)) return;
  --t_op_depth;
  auto* op = static_cast<TimedOp*>(context);
  if (op == nullptr) return;
  const double seconds = std::chrono::duration<double>(Clock::now() - op->start).count();
  auto& s = state();
  std::lock_guard<std::mutex> lock(s.mutex);
  auto& entry = s.ops[(s.open.empty() ? std::string() : s.open.back().path) + ":" + fn.name()];
  entry.seconds += seconds;
  ++entry.calls;
}

}  // namespace

PartProfiler::PartProfiler(bool count_flops) {
  TORCH_CHECK(!g_active.exchange(true), "PartProfiler: another profiler is already alive");
  reset();
  g_track_rss = tracks_peak_rss();
  handles_.push_back(at::addGlobalCallback(
      at::RecordFunctionCallback(part_enter, part_exit).scopes({at::RecordScope::USER_SCOPE})));
  if (count_flops) {
    handles_.push_back(at::addGlobalCallback(at::RecordFunctionCallback(call_enter, call_exit)
                                                 .needsInputs(true)
                                                 .needsOutputs(true)
                                                 .scopes({at::RecordScope::FUNCTION, at::RecordScope::BACKWARD_FUNCTION})));
    handles_.push_back(at::addGlobalCallback(
        at::RecordFunctionCallback(op_enter, op_exit).scopes({at::RecordScope::FUNCTION, at::RecordScope::BACKWARD_FUNCTION})));
  }
  // Registered last: a node's part opens after op_enter has started the node's timer and closes after
  // op_exit has booked it, so the node is listed under its part ("backward/depth_head:ConvolutionBackward0").
  handles_.push_back(
      at::addGlobalCallback(at::RecordFunctionCallback(grad_enter, grad_exit).scopes({at::RecordScope::BACKWARD_FUNCTION})));
}

PartProfiler::~PartProfiler() {
  for (auto h : handles_) at::removeCallback(h);
  g_active = false;
}

std::map<std::string, PartStats> PartProfiler::parts() const {
  auto& s = state();
  std::lock_guard<std::mutex> lock(s.mutex);
  return s.stats;
}

bool PartProfiler::tracks_peak_rss() {
  static const bool ok = reset_resident_peak() && trig::resident_peak_mb() > 0;
  return ok;
}

std::map<std::string, PartStats> PartProfiler::ops() const {
  auto& s = state();
  std::lock_guard<std::mutex> lock(s.mutex);
  return s.ops;
}

void PartProfiler::reset() {
  auto& s = state();
  std::lock_guard<std::mutex> lock(s.mutex);
  s.stats.clear();
  s.ops.clear();
  s.open.clear();
  s.forward_parts.clear();
}

}  // namespace trig
