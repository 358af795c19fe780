// trig_bench: measured speed and memory of the model's building blocks, one case per process so
// that the reported peak RSS belongs to that case alone (scripts/bench_model.sh runs them all).
//
//   trig_bench sgemm
//   trig_bench layer --kind traj|rig|vggt --frames 21 --cameras 6 --dim 128 --heads 2 --height 112 --width 196
//   trig_bench forward --config configs/model/tiny.yaml --frames 4 --cameras 6 --height 294 --width 518
//   trig_bench forward ... --parts     (+ per part: seconds, GFLOP, GFLOP/s and % of this process's sgemm)
//   trig_bench conv3x3 --batch 6 --in 256 --out 256 --height 84 --width 148   (direct vs Winograd)
//   trig_bench allreduce --mb 64 --device cuda     (one rank, or the ranks of a torchrun-style launch)
//
// Each prints one line: key=value pairs (seconds, peak_rss_mb, gflops, ...).

#include <ATen/ATen.h>
#include <c10/core/InferenceMode.h>
#include <spdlog/spdlog.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <iostream>
#include <map>
#include <memory>
#include <optional>
#include <utility>

#include "tools/common/cli.h"
#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/core/runtime.h"
#include "trig/core/profiling.h"
#include "trig/data/loader.h"
#include "trig/data/sampler.h"
#include "trig/model/aggregator.h"
#include "trig/model/trig_model.h"
#include "trig/model/winograd.h"
#include "trig/train/distributed.h"
#include "trig/core/compat.h"

namespace {

double peak_rss_mb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss / 1024.0;  // Linux reports KiB
}

// Waits for the device's queued work (a no-op on the CPU), so that timings cover it.
void sync(const at::Tensor& t) {
  if (t.defined() && t.is_cuda()) (void)t.sum().item<double>();
}

// A scene seen through the generic path only: image() + depth() + to_model_input (Scene's default
// model_view), to compare a reader's fast path with.
class ReferencePathScene final : public trig::data::Scene {
 public:
  explicit ReferencePathScene(trig::data::ScenePtr inner) : inner_(std::move(inner)) {}
  const trig::data::SceneInfo& info() const override { return inner_->info(); }
  at::Tensor image(size_t frame, size_t camera) const override { return inner_->image(frame, camera); }
  at::Tensor depth(size_t frame, size_t camera) const override { return inner_->depth(frame, camera); }

 private:
  trig::data::ScenePtr inner_;
};

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double sgemm_gflops() {
  const int64_t n = 2048;
  const auto a = at::rand({n, n}), b = at::rand({n, n});
  auto c = at::matmul(a, b);
  const auto t0 = std::chrono::steady_clock::now();
  const int reps = 5;
  for (int i = 0; i < reps; ++i) c = at::matmul(a, b);
  return 2.0 * n * n * n * reps / seconds_since(t0) / 1e9;
}

// One struct per subcommand: its options (added to its CLI::App) and its run. Each prints its own
// key=value lines; allreduce runs with gradients as they are, the others without autograd.

struct ViewSizes {
  int64_t frames = 21, cameras = 6, height = 112, width = 196, reps = 1;
  void add(CLI::App* sub) {
    sub->add_option("--frames", frames, "T");
    sub->add_option("--cameras", cameras, "C");
    sub->add_option("--height", height, "Image height (multiple of 14)");
    sub->add_option("--width", width, "Image width (multiple of 14)");
    sub->add_option("--reps", reps, "Timed repetitions (the mean is reported; one warm-up run first)");
  }
};

struct SgemmCase {
  CLI::App* app = nullptr;
  void add(CLI::App& parent) { app = parent.add_subcommand("sgemm", "Single-precision GEMM rate (2048², 5 reps)"); }
  int run(c10::Device) const {
    std::printf("case=sgemm threads=%d gflops=%.1f\n", at::get_num_threads(), sgemm_gflops());
    return 0;
  }
};

struct LayerCase {
  CLI::App* app = nullptr;
  ViewSizes sizes;
  std::string kind = "traj", kernel = "auto";
  int64_t dim = 128, heads = 2, chunk_mb = 64;

  void add(CLI::App& parent) {
    app = parent.add_subcommand("layer", "One aggregator layer: traj (frame→temporal), rig (frame→global) or vggt (frame→global)");
    sizes.add(app);
    app->add_option("--kind", kind, "traj, rig or vggt")->check(CLI::IsMember({"traj", "rig", "vggt"}));
    app->add_option("--dim", dim, "Token width D");
    app->add_option("--heads", heads, "Attention heads");
    app->add_option("--chunk-mb", chunk_mb, "Score-block budget of the chunked attention kernel (MiB)");
    app->add_option("--kernel", kernel, "auto, sdpa, chunked or materialized")
        ->check(CLI::IsMember({"auto", "sdpa", "chunked", "materialized"}));
  }

  int run(c10::Device device) const {
    using trig::model::BlockKind;
    trig::model::BlockOptions bo;
    bo.dim = dim;
    bo.num_heads = heads;
    bo.qk_norm = true;
    bo.rope_frequency = 100;
    bo.kernel = trig::model::parse_attention_kernel(kernel);
    trig::model::set_attention_chunk_bytes(chunk_mb << 20);
    // traj = frame → temporal; rig = frame → global (as one Rig block); vggt = frame → global.
    const std::vector<BlockKind> kinds = kind == "traj" ? std::vector<BlockKind>{BlockKind::kFrame, BlockKind::kTemporal}
                                                        : std::vector<BlockKind>{BlockKind::kFrame, BlockKind::kGlobal};
    std::vector<trig::model::Block> blocks;
    for (size_t i = 0; i < kinds.size(); ++i) blocks.emplace_back(bo);
    const int64_t s = sizes.frames * sizes.cameras, hp = sizes.height / 14, wp = sizes.width / 14, pp = hp * wp + 5;
    for (auto& block : blocks) block->to(device);
    const auto tokens = at::randn({s, pp, dim}, at::TensorOptions().device(device));
    const auto pos = trig::model::patch_positions(s, hp, wp, 5, device);
    const auto once = [&] {
      auto x = tokens;
      for (size_t i = 0; i < kinds.size(); ++i) x = trig::model::run_block(*blocks[i], kinds[i], x, pos, 1, sizes.frames);
      sync(x);
      return x;
    };
    once();
    const auto t0 = std::chrono::steady_clock::now();
    for (int64_t r = 0; r < sizes.reps; ++r) once();
    std::printf("case=layer kind=%s views=%ldx%ld dim=%ld heads=%ld size=%ldx%ld tokens_per_view=%ld seconds=%.3f peak_rss_mb=%.0f\n",
                kind.c_str(), sizes.cameras, sizes.frames, dim, heads, sizes.height, sizes.width, pp,
                seconds_since(t0) / sizes.reps, peak_rss_mb());
    return 0;
  }
};

struct ForwardCase {
  CLI::App* app = nullptr;
  ViewSizes sizes;
  std::string config_path;
  std::vector<std::string> overrides;
  bool backward = false, inference_mode = false, bf16 = false, parts = false;

  void add(CLI::App& parent) {
    app = parent.add_subcommand("forward", "A full model forward pass");
    sizes.add(app);
    app->add_option("--config", config_path, "Model config")->required();
    app->add_option("--set", overrides, "Config overrides");
    app->add_flag("--backward", backward, "Time a training step instead: forward + backward of a loss on every output");
    app->add_flag("--inference-mode", inference_mode, "Run the forward under c10::InferenceMode instead of no-grad");
    app->add_flag("--bf16", bf16, "Run under bf16 autocast (CUDA only)");
    app->add_flag("--parts", parts, "Per part (dino, aggregator, camera_head, depth_head, point_head, backward): time, "
                                    "FLOPs counted from the shapes (one untimed pass first), GFLOP/s and % of sgemm");
  }

  int run(c10::Device device) const {
    c10::optional<at::NoGradGuard> no_grad;
    c10::optional<c10::InferenceMode> inference;
    if (!backward && inference_mode) {
      inference.emplace();
    } else if (!backward) {
      no_grad.emplace();
    }
    const int64_t frames = sizes.frames, cameras = sizes.cameras, reps = sizes.reps;
    const auto config = trig::Config::load(config_path, overrides);
    const auto options = trig::read_options<trig::model::ModelOptions>(config, "model");
    trig::model::TrigModel model(options);
    if (backward) {
      model->train();
    } else {
      model->eval();
    }
    TRIG_CHECK(!bf16 || device.is_cuda(), "", "--bf16", "bf16 autocast needs --device cuda");
    model->to(device);
    const auto images = at::rand({1, frames * cameras, 3, sizes.height, sizes.width}, at::TensorOptions().device(device));
    const double rss_model = peak_rss_mb();
    const auto step = [&] {
      const trig::compat::CudaAutocastGuard autocast(bf16);
      const auto out = model->forward(images, frames);
      if (!backward) return sync(out.pose_enc);
      at::Tensor loss = out.pose_enc.abs().mean();
      if (out.depth.defined()) loss = loss + out.depth.mean() + out.depth_conf.mean();
      if (out.world_points.defined()) loss = loss + out.world_points.abs().mean() + out.world_points_conf.mean();
      TRIG_PART("backward");
      loss.backward();
      sync(loss);
    };
    // The first (cold) step; with --parts then the sgemm rate of this process and one untimed pass that
    // counts the FLOPs and the time inside the counted kernels per part; the timed passes below run
    // under a profiler that only times the parts.
    auto t0 = std::chrono::steady_clock::now();
    step();
    const double first = seconds_since(t0);
    const double cold_peak = peak_rss_mb();
    double sgemm_rate = 0;
    std::map<std::string, trig::PartStats> counted, op_times;
    std::optional<trig::PartProfiler> part_timer;
    if (parts) {
      sgemm_rate = sgemm_gflops();
      {
        trig::PartProfiler counter(/*count_flops=*/true);
        step();
        counted = counter.parts();
        op_times = counter.ops();
      }
      part_timer.emplace(/*count_flops=*/false);
    }
    // The part profiler resets the resident high-water mark at each part, so the process's peak is the
    // largest of the peak before it, what getrusage reports now and every part's peak.
    const auto process_peak_mb = [&] {
      double peak = std::max({rss_model, cold_peak, peak_rss_mb()});
      for (const auto& [name, t] : counted) peak = std::max(peak, t.peak_rss_mb);
      if (part_timer)
        for (const auto& [name, t] : part_timer->parts()) peak = std::max(peak, t.peak_rss_mb);
      return peak;
    };
    double mean = first;
    if (reps > 0) {
      if (part_timer) part_timer->reset();
      t0 = std::chrono::steady_clock::now();
      for (int64_t r = 0; r < reps; ++r) step();
      mean = seconds_since(t0) / reps;
    }
    std::printf("case=%s model=%s schedule=%s attention=%s device=%s bf16=%d views=%ldx%ld size=%ldx%ld threads=%d "
                "first_seconds=%.2f seconds=%.3f model_rss_mb=%.0f peak_rss_mb=%.0f\n",
                backward ? "train_step" : "forward", options.name.c_str(), options.schedule.c_str(),
                trig::model::attention_kernel_name(trig::model::resolve_attention_kernel(trig::model::parse_attention_kernel(options.attention))),
                device.str().c_str(), bf16 ? 1 : 0, cameras, frames, sizes.height, sizes.width, at::get_num_threads(), first,
                mean, rss_model, process_peak_mb());
    if (parts) print_parts(reps > 0 ? part_timer->parts() : counted, counted, op_times, reps, mean, sgemm_rate);
    return 0;
  }

  // Times are per step: the timed reps (or the counting pass when --reps 0). kernel_pct: the share of
  // the part's time (in the counting pass) spent inside the counted matrix, convolution and attention
  // calls, kernel_gflops their own rate; the rest is element-wise work and copies.
  static void print_parts(const std::map<std::string, trig::PartStats>& timed,
                          const std::map<std::string, trig::PartStats>& counted,
                          const std::map<std::string, trig::PartStats>& op_times, int64_t reps, double mean,
                          double sgemm_rate) {
    const double steps = reps > 0 ? static_cast<double>(reps) : 1.0;
    double flops_total = 0, parts_seconds = 0;
    for (const auto& [name, c] : counted) flops_total += c.flops;
    std::printf("case=part name=sgemm gflops=%.1f threads=%d\n", sgemm_rate, at::get_num_threads());
    const trig::PartStats none;
    const auto row = [&](const std::string& name, double secs, const trig::PartStats& c, double calls, double peak_mb) {
      const double rate = secs > 0 ? c.flops / secs / 1e9 : 0.0;
      const double kernel_pct = c.seconds > 0 ? 100.0 * c.kernel_seconds / c.seconds : 0.0;
      const double kernel_rate = c.kernel_seconds > 0 ? c.flops / c.kernel_seconds / 1e9 : 0.0;
      std::printf("case=part name=%s seconds=%.3f gflop=%.2f gflops=%.1f pct_sgemm=%.0f calls=%.0f peak_rss_mb=%.0f "
                  "kernel_pct=%.0f kernel_gflops=%.1f\n",
                  name.c_str(), secs, c.flops / 1e9, rate, 100.0 * rate / sgemm_rate, calls, peak_mb, kernel_pct,
                  kernel_rate);
    };
    for (const auto& [name, t] : timed) {
      if (name.empty()) continue;
      const auto it = counted.find(name);
      parts_seconds += t.seconds / steps;
      row(name, t.seconds / steps, it == counted.end() ? none : it->second, static_cast<double>(t.calls) / steps,
          t.peak_rss_mb);
    }
    // Outside every part: the loss, input preparation, the prior ("other" has no counting-pass time).
    const auto outside = counted.find("");
    row("other", mean - parts_seconds, outside == counted.end() ? none : outside->second, 0, 0);
    // The operators behind each part (counting pass), the 8 longest per part.
    std::map<std::string, std::vector<std::pair<std::string, trig::PartStats>>> by_part;
    for (const auto& [key, t] : op_times) {
      const auto colon = key.find(':');
      by_part[key.substr(0, colon)].emplace_back(key.substr(colon + 1), t);
    }
    for (auto& [part, list] : by_part) {
      if (part.empty()) continue;
      std::sort(list.begin(), list.end(), [](const auto& a, const auto& b) { return a.second.seconds > b.second.seconds; });
      for (size_t i = 0; i < list.size() && i < 8; ++i)
        std::printf("case=op part=%s name=%s seconds=%.3f calls=%ld\n", part.c_str(), list[i].first.c_str(),
                    list[i].second.seconds, static_cast<long>(list[i].second.calls));
    }
    std::printf("case=part name=total seconds=%.3f gflop=%.2f gflops=%.1f pct_sgemm=%.0f\n", mean, flops_total / 1e9,
                flops_total / mean / 1e9, 100.0 * flops_total / mean / 1e9 / sgemm_rate);
  }
};

struct LoaderCase {
  CLI::App* app = nullptr;
  std::string data_type = "prepared", data_root;
  int64_t workers = 1, frames = 21, repeat = 3, input_height = 0;
  std::vector<std::string> reader_options;
  bool reference_path = false, full_decode = false;

  void add(CLI::App& parent) {
    app = parent.add_subcommand("loader", "Clip loading throughput (decode + resize + depth) in views/s");
    app->add_option("--type", data_type, "Reader type");
    app->add_option("--root", data_root, "Dataset root")->required();
    app->add_option("--workers", workers, "Loader threads");
    app->add_option("--frames", frames, "T per clip");
    app->add_option("--reader-option", reader_options, "Reader-specific setting key=value (repeatable)");
    app->add_option("--repeat", repeat, "Timed passes over the clip list, after one untimed warm-up pass")
        ->check(CLI::PositiveNumber);
    app->add_option("--height", input_height, "Model input height (0 = camera 0's height at width 518)");
    app->add_flag("--reference", reference_path, "Load through image() + depth() + to_model_input, not the reader's model_view");
    app->add_flag("--full-decode", full_decode, "Decode JPEGs at full size (resize.reduced_decode = false)");
  }

  int run(c10::Device) const {
    trig::data::ReaderOptions ro;
    ro.type = data_type;
    ro.root = data_root;
    for (const auto& kv : reader_options) {
      const auto eq = kv.find('=');
      if (eq == std::string::npos || eq == 0) throw trig::Error("", "--reader-option", "expected key=value, got '" + kv + "'");
      ro.extra[kv.substr(0, eq)] = kv.substr(eq + 1);
    }
    auto scenes = trig::data::open_scenes(ro);
    if (reference_path) {
      for (auto& scene : scenes) scene = std::make_shared<ReferencePathScene>(scene);
    }
    trig::data::ClipOptions co;
    co.frames = frames;
    const auto clips = trig::data::enumerate_clips(scenes, co);
    TRIG_CHECK(!clips.empty(), data_root, "", "no clips of ", frames, " frames");
    trig::data::ResizeOptions resize;
    resize.reduced_decode = !full_decode;
    const auto& cam0 = scenes.front()->info().cameras.at(0);
    resize.height = input_height > 0 ? input_height : trig::data::resized_height(cam0.width, cam0.height, resize);
    resize.check();
    // `passes` passes over the clip list through one loader (so that workers overlap across passes even
    // with a single clip); returns the views and seconds.
    const auto pass = [&](int64_t passes) {
      const auto t0 = std::chrono::steady_clock::now();
      const int64_t n = static_cast<int64_t>(clips.size());
      trig::data::ClipLoader clip_loader(
          [&](int64_t k) { return trig::data::load_clip(*scenes[clips[k % n].scene], clips[k % n], resize); }, n * passes,
          {workers, 2 * workers, false});
      int64_t views = 0;
      while (auto clip = clip_loader.next()) views += clip->frames() * clip->cameras();
      return std::make_pair(views, seconds_since(t0));
    };
    const auto [warm_views, warm_secs] = pass(1);  // file cache, remap tables
    trig::reset_stage_timing();
    trig::enable_stage_timing(true);
    const auto [views, secs] = pass(repeat);
    std::printf("case=loader type=%s path=%s decode=%s workers=%ld intra_op_threads=%d clips=%zu input=%ldx%ld "
                "warmup_views_per_s=%.1f repeat=%ld views=%ld seconds=%.2f views_per_s=%.1f\n",
                data_type.c_str(), reference_path ? "reference" : "model_view", full_decode ? "full" : "reduced", workers,
                at::get_num_threads(), clips.size(), resize.width, resize.height, warm_views / warm_secs, repeat, views,
                secs, views / secs);
    // Per stage, summed over the loader threads (the rest: copies, crop/pad, collation, queueing).
    const auto stages = trig::stage_seconds();
    std::printf("case=loader_stages ms_per_view:");
    double staged = 0;
    for (size_t i = 0; i < stages.size(); ++i) {
      std::printf(" %s=%.2f", trig::stage_name(static_cast<trig::Stage>(i)), stages[i] * 1e3 / views);
      staged += stages[i];
    }
    std::printf(" other=%.2f\n", (secs * workers - staged) * 1e3 / views);
    return 0;
  }
};

struct Conv3x3Case {
  CLI::App* app = nullptr;
  int64_t batch = 6, in = 256, out = 256, height = 84, width = 148, block = 0, reps = 1;

  void add(CLI::App& parent) {
    app = parent.add_subcommand("conv3x3", "One 3×3 stride-1 convolution: oneDNN direct (NCHW and channels-last) "
                                           "against Winograd F(4×4, 3×3), and oneDNN's backward (input, weight "
                                           "and bias gradients); the rates count the direct FLOPs");
    app->add_option("--batch", batch, "N")->check(CLI::PositiveNumber);
    app->add_option("--in", in, "Input channels")->check(CLI::PositiveNumber);
    app->add_option("--out", out, "Output channels")->check(CLI::PositiveNumber);
    app->add_option("--height", height, "Feature map height")->check(CLI::PositiveNumber);
    app->add_option("--width", width, "Feature map width")->check(CLI::PositiveNumber);
    app->add_option("--block", block, "Winograd tiles per block (0: the default)");
    app->add_option("--reps", reps, "Timed repetitions (the best is reported; one warm-up run first)");
  }

  int run(c10::Device) const {
    const auto x = at::randn({batch, in, height, width});
    const auto w = at::randn({out, in, 3, 3}) * std::sqrt(2.0 / (9.0 * in));
    const auto b = at::randn({out});
    const double gflop = 2.0 * batch * out * in * 9 * height * width / 1e9;
    const auto x_last = x.contiguous(at::MemoryFormat::ChannelsLast);
    const auto w_last = w.contiguous(at::MemoryFormat::ChannelsLast);
    const auto best_of = [&](const std::function<at::Tensor()>& run) {
      (void)run();
      double best = 1e30;
      for (int64_t r = 0; r < std::max<int64_t>(reps, 1); ++r) {
        const auto t0 = std::chrono::steady_clock::now();
        (void)run();
        best = std::min(best, seconds_since(t0));
      }
      return best;
    };
    const double sgemm_rate = sgemm_gflops();
    const auto reference = at::conv2d(x.to(at::kDouble), w.to(at::kDouble), b.to(at::kDouble), 1, 1);
    // The backward of a loss whose gradient is g: the input's, weight's and bias's gradients.
    const auto g = at::randn({batch, out, height, width}).contiguous(at::MemoryFormat::ChannelsLast);
    const std::vector<int64_t> bias_sizes{out};
    const auto direct_backward = [&](const at::Tensor& gx, const at::Tensor& xx, const at::Tensor& ww) {
      return at::convolution_backward(gx, xx, ww, bias_sizes, {1, 1}, {1, 1}, {1, 1}, false, {0, 0}, 1, {true, true, true});
    };
    const auto reference_grad = std::get<0>(direct_backward(g.to(at::kDouble), x.to(at::kDouble), w.to(at::kDouble)));
    const auto error = [](const at::Tensor& y, const at::Tensor& ref) {
      return ((y.to(at::kDouble) - ref).abs().max() / ref.abs().max()).item<double>();
    };
    std::printf("case=conv3x3 name=sgemm gflops=%.1f threads=%d\n", sgemm_rate, at::get_num_threads());
    struct Run {
      std::string name;
      std::function<at::Tensor()> run;  // returns the output (forward) or the input's gradient (backward)
      const at::Tensor* reference;
      double passes;                    // in units of the forward's FLOPs
    };
    const std::vector<Run> runs{
        {"direct_nchw", [&] { return at::conv2d(x, w, b, 1, 1); }, &reference, 1},
        {"direct_channels_last", [&] { return at::conv2d(x_last, w_last, b, 1, 1); }, &reference, 1},
        {"winograd", [&] { return trig::model::winograd_conv3x3_forward(x_last, w, b, block); }, &reference, 1},
        {"backward_direct_channels_last", [&] { return std::get<0>(direct_backward(g, x_last, w_last)); },
         &reference_grad, 2}};
    for (const auto& r : runs) {
      const double secs = best_of(r.run);
      const double flop = gflop * r.passes;
      std::printf("case=conv3x3 name=%s batch=%ld in=%ld out=%ld height=%ld width=%ld seconds=%.4f gflop=%.2f "
                  "gflops=%.1f pct_sgemm=%.0f max_rel_error=%.2e\n",
                  r.name.c_str(), batch, in, out, height, width, secs, flop, flop / secs, 100.0 * flop / secs / sgemm_rate,
                  error(r.run(), *r.reference));
    }
    return 0;
  }
};

struct AllreduceCase {
  CLI::App* app = nullptr;
  int64_t mb = 64, reps = 1;
  std::string collective = "all_reduce";

  void add(CLI::App& parent) {
    app = parent.add_subcommand("allreduce", "All-reduce through the project's communicator: one rank (NCCL on CUDA) "
                                             "or the ranks of a torchrun-style launch; checks the sum and prints GB/s");
    app->add_option("--mb", mb, "Buffer size (MiB, float32)");
    app->add_option("--reps", reps, "Timed repetitions");
    app->add_option("--collective", collective, "all_reduce (data parallel) or reduce_scatter (ZeRO-1, 25 MiB rounds)")
        ->check(CLI::IsMember({"all_reduce", "reduce_scatter"}));
  }

  int run(c10::Device device) const {
    auto env = trig::train::DistributedEnv::from_environment();
    const auto comm = trig::train::Communicator::create(env, device, std::chrono::milliseconds(60000),
                                                        /*backend_for_one_rank=*/true);
    const int64_t n = mb * (1 << 20) / 4 / env.world_size * env.world_size;
    auto buffer = at::full({n}, static_cast<double>(env.rank + 1), at::TensorOptions().device(device));
    const double expected = env.world_size * (env.world_size + 1) / 2.0;
    const auto once = [&] {
      if (collective == "all_reduce") {
        comm->all_reduce_sum(buffer);
        return buffer;
      }
      return comm->reduce_scatter_mean(buffer) * static_cast<double>(env.world_size);
    };
    const double error = (once() - expected).abs().max().item<double>();
    TRIG_CHECK(error == 0, "", "allreduce", "sum is off by ", error, " (expected ", expected, ")");
    const auto t0 = std::chrono::steady_clock::now();
    for (int64_t r = 0; r < reps; ++r) {
      if (collective == "all_reduce") buffer.fill_(static_cast<double>(env.rank + 1));
      sync(once());
    }
    const double secs = seconds_since(t0) / std::max<int64_t>(reps, 1);
    // Peak RSS: on the store backend rank 0 also serves the store, so rank 0 minus another rank is what
    // the server held at its peak.
    std::printf("case=allreduce collective=%s backend=%s rank=%ld world=%ld device=%s mb=%ld sum_ok=1 seconds=%.5f "
                "gb_per_s=%.2f peak_rss_mb=%.0f\n",
                collective.c_str(), comm->backend_name().c_str(), env.rank, env.world_size, device.str().c_str(), mb,
                secs, n * 4.0 / secs / 1e9, trig::resident_peak_mb());
    return 0;
  }
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Benchmarks of TRIG's layers and forward passes", "trig_bench"};
  trig::tools::CommonArgs common;
  trig::tools::add_common_options(app, common);
  app.require_subcommand(1);
  SgemmCase sgemm;
  LayerCase layer;
  ForwardCase forward;
  LoaderCase loader;
  Conv3x3Case conv3x3;
  AllreduceCase allreduce;
  sgemm.add(app);
  layer.add(app);
  forward.add(app);
  loader.add(app);
  conv3x3.add(app);
  allreduce.add(app);
  return trig::tools::run_tool(app, common, argc, argv, [&](c10::Device device) {
    if (allreduce.app->parsed()) return allreduce.run(device);
    if (forward.app->parsed()) return forward.run(device);  // chooses its own autograd mode
    const at::NoGradGuard no_grad;
    if (sgemm.app->parsed()) return sgemm.run(device);
    if (conv3x3.app->parsed()) return conv3x3.run(device);
    if (loader.app->parsed()) return loader.run(device);
    return layer.run(device);
  });
}
