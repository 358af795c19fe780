#include "trig/eval/report.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "trig/core/error.h"
#include "trig/eval/metrics.h"
#include "trig/io/file.h"
#include "trig/io/plot.h"

namespace trig::eval {
namespace {

nlohmann::json number(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

nlohmann::json metrics_json(const std::map<std::string, double>& m) {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& [k, v] : m) j[k] = number(v);
  return j;
}

// Metric value for tables: Acc/Comp in metres (3 decimals), AbsRel 3, δ as %, AUC/RRA/RTA as %.
std::string table_value(const std::string& name, double v) {
  if (name == "delta_1.25") return io::format_fixed(100.0 * v, 2);
  if (name == "acc" || name == "comp" || name == "abs_rel") return io::format_fixed(v, 3);
  return io::format_fixed(v, 2);
}

std::string label(const std::string& name) {
  if (name == "acc") return "Acc ↓";
  if (name == "comp") return "Comp ↓";
  if (name == "abs_rel") return "AbsRel ↓";
  if (name == "delta_1.25") return "δ<1.25 ↑";
  std::string n = name;
  std::transform(n.begin(), n.end(), n.begin(), ::toupper);
  return n + " ↑";
}

std::string table(const std::string& title, const std::vector<std::string>& metrics,
                  const std::vector<BenchmarkResult>& results, const ReportOptions& report,
                  const std::string& prior_row = "") {
  std::ostringstream os;
  os << "### " << title << "\n\n| Method | Sim(3) |";
  for (const auto& r : results)
    for (const auto& m : metrics) os << " " << r.benchmark << " " << label(m) << " |";
  os << "\n|---|---|";
  for (size_t i = 0; i < results.size() * metrics.size(); ++i) os << "---:|";
  os << "\n| " << report.method << " | " << (results.empty() || results[0].align == "none" ? "✗" : "✓") << " |";
  for (const auto& r : results)
    for (const auto& m : metrics) os << " " << table_value(m, r.metrics.at(m)) << " |";
  // The prior fed in, scored the same way: a model row equal to it echoes its input.
  if (!prior_row.empty()) {
    os << "\n| " << prior_row << " | ✗ |";
    for (const auto& r : results)
      for (const auto& m : metrics) {
        const auto it = r.metrics.find("prior_" + m);
        os << " " << (it == r.metrics.end() ? std::string("—") : table_value(m, it->second)) << " |";
      }
  }
  os << "\n\n";
  return os.str();
}

// What the pose numbers mean, by the prior that was fed in.
std::string prior_sentence(const std::string& prior) {
  if (prior == "full")
    return "Prior fed in: full (the ground-truth rig and ego trajectory): the model's poses can echo their input, so "
           "the row \"prior fed in\" scores that input by the same protocol (100 = exact); a model row equal to it is "
           "an echo, not an estimate.";
  if (prior == "rig")
    return "Prior fed in: rig (the calibration only, no ego poses): the pose numbers are the model's own ego-motion "
           "estimate.";
  if (prior == "none") return "Prior fed in: none: the pose numbers are the model's own estimate, in normalised units.";
  return "Prior fed in: not recorded (saved predictions): check how they were made before reading the pose numbers.";
}

void write_text(const std::filesystem::path& file, const std::string& text) { io::write_file_atomic(file, text); }

}  // namespace

std::string ground_truth_note(const std::vector<BenchmarkResult>& results) {
  bool synthetic = false, real = false;
  for (const auto& r : results) (r.dataset == "synthetic" || r.benchmark.rfind("synthetic", 0) == 0 ? synthetic : real) = true;
  if (synthetic && !real) return "Ground truth: exact rendered depth (synthetic scenes).";
  if (synthetic) return "Ground truth: LiDAR depth for the real datasets (no MoGe-2 densification, DESIGN §5.3), exact rendered depth for the synthetic scenes.";
  return "Ground truth: LiDAR depth (no MoGe-2 densification, DESIGN §5.3).";
}

namespace {
std::string note_of(const std::vector<BenchmarkResult>& results, const ReportOptions& report) {
  return report.note.empty() ? ground_truth_note(results) : report.note;
}
}  // namespace

nlohmann::json results_json(const std::vector<BenchmarkResult>& results, const EvalOptions& options,
                            const ReportOptions& report) {
  nlohmann::json j;
  j["method"] = report.method;
  j["source"] = report.source;
  j["note"] = note_of(results, report);
  j["protocol"] = {{"clip_frames", options.clip_frames},
                   {"align", options.align},
                   {"min_depth", options.min_depth},
                   {"max_ray_depth", options.max_ray_depth},
                   {"min_pose_pixels", options.min_pose_pixels},
                   {"auc_thresholds", options.auc_thresholds},
                   {"frame", "first-frame ego, RDF axes"},
                   {"prior", options.prior_fed.empty() ? "not recorded" : options.prior_fed}};
  j["benchmarks"] = nlohmann::json::array();
  for (const auto& r : results) {
    nlohmann::json b;
    b["benchmark"] = r.benchmark;
    b["dataset"] = r.dataset;
    b["prior"] = options.prior_fed.empty() ? "not recorded" : options.prior_fed;
    b["metrics"] = metrics_json(r.metrics);
    b["scenes"] = r.scenes.size();
    b["clips"] = r.clips.size();
    b["views"] = r.views;
    b["seconds"] = r.seconds;
    b["views_per_second"] = r.seconds > 0 ? nlohmann::json(static_cast<double>(r.views) / r.seconds) : nlohmann::json(nullptr);
    b["nan_clips"] = r.nan_clips;
    nlohmann::json scenes = nlohmann::json::array();
    for (const auto& s : r.scenes)
      scenes.push_back({{"scene", s.scene}, {"clips", s.clips}, {"frames", s.frames}, {"metrics", metrics_json(s.metrics)}});
    b["per_scene"] = scenes;
    j["benchmarks"].push_back(b);
  }
  return j;
}

std::string markdown_tables(const std::vector<BenchmarkResult>& results, const EvalOptions& options,
                            const ReportOptions& report) {
  std::vector<std::string> pose;
  for (auto t : options.auc_thresholds) pose.push_back("auc@" + std::to_string(t));
  std::ostringstream os;
  os << "# Evaluation: " << report.method << "\n\n";
  if (!report.source.empty()) os << "Source: `" << report.source << "`. ";
  os << "Protocol: non-overlapping " << options.clip_frames << "-frame clips, all cameras, first-frame ego frame (RDF), "
     << "valid = depth ≥ " << options.min_depth << " m and ego ray depth < " << options.max_ray_depth
     << " m; alignment: " << options.align
     << (options.points == "depth" ? "; points: depth map + predicted cameras" : "") << ". Acc/Comp in metres, δ and AUC in %. " << note_of(results, report) << "\n\n";
  os << table("Reconstruction", {"acc", "comp"}, results, report);
  os << table("Depth", {"abs_rel", "delta_1.25"}, results, report);
  os << table("Pose", pose, results, report, scores_prior(options) ? "prior fed in (full)" : "");
  os << prior_sentence(options.prior_fed) << "\n\n";
  bool any_nan = false;
  for (const auto& r : results) any_nan |= !r.nan_clips.empty();
  if (any_nan) {
    os << "### NaN clips (reported, excluded from their scene)\n\n";
    for (const auto& r : results)
      for (const auto& l : r.nan_clips) os << "- " << r.benchmark << ": " << l << "\n";
    os << "\n";
  }
  return os.str();
}

std::string results_csv(const std::vector<BenchmarkResult>& results, const EvalOptions& options) {
  const auto names = metric_names(options);
  std::ostringstream os;
  os << "benchmark,scenes,clips,views,nan_clips";
  for (const auto& n : names) os << "," << n;
  os << "\n";
  for (const auto& r : results) {
    os << r.benchmark << "," << r.scenes.size() << "," << r.clips.size() << "," << r.views << "," << r.nan_clips.size();
    for (const auto& n : names) os << "," << io::format_fixed(r.metrics.at(n), 6);
    os << "\n";
  }
  return os.str();
}

std::string scenes_csv(const std::vector<BenchmarkResult>& results, const EvalOptions& options) {
  const auto names = metric_names(options);
  std::ostringstream os;
  os << "benchmark,scene,clips,frames";
  for (const auto& n : names) os << "," << n;
  os << "\n";
  for (const auto& r : results)
    for (const auto& s : r.scenes) {
      os << r.benchmark << "," << s.scene << "," << s.clips << "," << s.frames;
      for (const auto& n : names) os << "," << io::format_fixed(s.metrics.at(n), 6);
      os << "\n";
    }
  return os.str();
}

std::string clips_csv(const std::vector<BenchmarkResult>& results, const EvalOptions& options) {
  const auto names = metric_names(options);
  std::ostringstream os;
  os << "benchmark,scene,clip,frames,valid_pixels";
  for (const auto& n : names) os << "," << n;
  os << ",invalid\n";
  for (const auto& r : results)
    for (const auto& c : r.clips) {
      os << r.benchmark << "," << c.scene << "," << c.clip << "," << c.frames << "," << c.valid_pixels;
      for (const auto& n : names) os << "," << io::format_fixed(c.metrics.at(n), 6);
      os << ",\"" << c.invalid << "\"\n";
    }
  return os.str();
}

void plot_pose_accuracy(const std::filesystem::path& file, const std::vector<BenchmarkResult>& results,
                        int64_t max_threshold) {
  io::PlotCanvas c;
  c.x1 = static_cast<double>(max_threshold);
  c.y1 = 100;
  c.axes("Pose accuracy vs threshold (max(RRA, RTA))", "threshold (degrees)", "% of frame pairs", std::min<int>(6, static_cast<int>(max_threshold)), 5);
  int k = 0;
  for (const auto& r : results) {
    std::vector<double> errors;
    for (const auto& clip : r.clips) errors.insert(errors.end(), clip.pair_errors.begin(), clip.pair_errors.end());
    const auto colour = io::kPlotColours[k % io::kPlotColours.size()];
    if (!errors.empty()) {
      const auto curve = accuracy_curve(errors, max_threshold);
      for (size_t i = 1; i < curve.size(); ++i)
        cv::line(c.image, {c.px(i - 1.0), c.py(curve[i - 1])}, {c.px(static_cast<double>(i)), c.py(curve[i])}, colour, 2, cv::LINE_AA);
    }
    cv::line(c.image, {c.image.cols - 190, c.top + 20 + 20 * k}, {c.image.cols - 160, c.top + 20 + 20 * k}, colour, 2);
    cv::putText(c.image, r.benchmark + " (" + std::to_string(errors.size()) + " pairs)", {c.image.cols - 155, c.top + 25 + 20 * k},
                cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    ++k;
  }
  io::write_png(file, c.image);
}

void plot_histogram(const std::filesystem::path& file, const std::vector<double>& values, double max_value, int64_t bins,
                    const std::string& title, const std::string& x_label) {
  TRIG_CHECK(bins >= 1 && max_value > 0, file.string(), "", "histogram needs bins >= 1 and a positive range");
  std::vector<double> counts(static_cast<size_t>(bins), 0.0);
  for (double v : values) {
    if (!std::isfinite(v) || v < 0) continue;
    const auto b = std::min<int64_t>(bins - 1, static_cast<int64_t>(v / max_value * static_cast<double>(bins)));  // overflow in the last bin
    counts[static_cast<size_t>(b)] += 1;
  }
  const double top = std::max(1.0, *std::max_element(counts.begin(), counts.end()));
  io::PlotCanvas c;
  c.x1 = max_value;
  c.y1 = top;
  c.axes(title + " (n = " + std::to_string(values.size()) + ", last bin includes overflow)", x_label, "count", 5, 4);
  for (int64_t b = 0; b < bins; ++b) {
    const double a = max_value * static_cast<double>(b) / static_cast<double>(bins);
    const double e = max_value * static_cast<double>(b + 1) / static_cast<double>(bins);
    cv::rectangle(c.image, {c.px(a) + 1, c.py(counts[b])}, {c.px(e) - 1, c.py(0)}, cv::Scalar(200, 120, 40), cv::FILLED);
  }
  io::write_png(file, c.image);
}

std::vector<std::filesystem::path> write_reports(const std::filesystem::path& dir, const std::vector<BenchmarkResult>& results,
                                                 const EvalOptions& options, const ReportOptions& report) {
  std::filesystem::create_directories(dir);
  std::vector<std::filesystem::path> written;
  auto text = [&](const char* name, const std::string& s) {
    write_text(dir / name, s);
    written.push_back(dir / name);
  };
  text("results.json", results_json(results, options, report).dump(2) + "\n");
  text("results.csv", results_csv(results, options));
  text("scenes.csv", scenes_csv(results, options));
  text("clips.csv", clips_csv(results, options));
  text("results.md", markdown_tables(results, options, report));
  const auto tmax = *std::max_element(options.auc_thresholds.begin(), options.auc_thresholds.end());
  plot_pose_accuracy(dir / "pose_accuracy.png", results, tmax);
  written.push_back(dir / "pose_accuracy.png");
  for (const auto& r : results) {
    std::vector<double> errors, acc;
    for (const auto& c : r.clips) {
      errors.insert(errors.end(), c.pair_errors.begin(), c.pair_errors.end());
      acc.insert(acc.end(), c.image_accuracy.begin(), c.image_accuracy.end());
    }
    const auto pe = dir / (r.benchmark + "_pose_error_hist.png");
    plot_histogram(pe, errors, static_cast<double>(tmax), tmax, r.benchmark + ": pose pair error", "max(RRA, RTA) (degrees)");
    double amax = 0;
    for (double a : acc)
      if (std::isfinite(a)) amax = std::max(amax, a);
    const auto ae = dir / (r.benchmark + "_accuracy_hist.png");
    plot_histogram(ae, acc, amax > 0 ? amax * 1.05 : 1.0, 30, r.benchmark + ": per-image Acc", "Acc (metres)");
    written.push_back(pe);
    written.push_back(ae);
  }
  return written;
}

}  // namespace trig::eval
