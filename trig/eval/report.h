#pragma once
// Evaluation reports (DESIGN §7): results.json, results.csv (one row per benchmark), scenes.csv (one row
// per benchmark × scene), clips.csv, results.md (the paper's layout: a reconstruction table Acc↓/Comp↓,
// a depth table AbsRel↓/δ<1.25↑ and a pose table AUC@τ↑, one column group per benchmark), and PNG plots
// drawn with OpenCV: pose accuracy vs threshold (one curve per benchmark), histograms of the pose pair
// errors and of the per-image accuracy.

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "trig/eval/protocol.h"

namespace trig::eval {

struct ReportOptions {
  std::string method = "TRIG";  // the row label in the tables
  std::string source;           // checkpoint or predictions folder (recorded in results.json)
  std::string note;              // empty: ground_truth_note() of the benchmarks scored
};

// What the depth ground truth is: LiDAR (no MoGe-2 densification, DESIGN §5.3) for the real datasets,
// exact rendered depth for synthetic scenes; both named where a run mixes them.
std::string ground_truth_note(const std::vector<BenchmarkResult>& results);

nlohmann::json results_json(const std::vector<BenchmarkResult>& results, const EvalOptions& options,
                            const ReportOptions& report);
// The three tables as Markdown.
std::string markdown_tables(const std::vector<BenchmarkResult>& results, const EvalOptions& options,
                            const ReportOptions& report);
std::string results_csv(const std::vector<BenchmarkResult>& results, const EvalOptions& options);
std::string scenes_csv(const std::vector<BenchmarkResult>& results, const EvalOptions& options);
std::string clips_csv(const std::vector<BenchmarkResult>& results, const EvalOptions& options);

// PNG plots ([3,H,W] pictures written with OpenCV).
void plot_pose_accuracy(const std::filesystem::path& file, const std::vector<BenchmarkResult>& results,
                        int64_t max_threshold_deg);
void plot_histogram(const std::filesystem::path& file, const std::vector<double>& values, double max_value,
                    int64_t bins, const std::string& title, const std::string& x_label);

// Writes every file above into `dir` (created); returns the paths written.
std::vector<std::filesystem::path> write_reports(const std::filesystem::path& dir,
                                                 const std::vector<BenchmarkResult>& results,
                                                 const EvalOptions& options, const ReportOptions& report);

}  // namespace trig::eval
