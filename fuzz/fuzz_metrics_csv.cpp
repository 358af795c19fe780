// metrics.csv: train::read_csv_columns (the loss-curve plot), and train::CsvLog reopening the file
// on a resume, as Trainer::run does (the trainer's columns, resumed at step 3: rows of step >= 3 and
// a last line cut short are dropped). A log that was resumed must then take one more row and read
// back with read_csv_columns: every column one value per row, the kept steps below 3, then 3.
#include <cmath>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "fuzz/fuzz_support.h"
#include "trig/train/scalar_log.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  static const std::vector<std::string> kColumns = {"loss", "depth_conf", "depth_reg", "depth_grad", "lr",
                                                    "grad_norm", "skipped", "step_seconds", "clips_per_second"};
  constexpr int64_t kResumeStep = 3;
  static const fuzz::fs::path run_dir = [] {
    const auto dir = fuzz::scratch_dir() / "run";
    fuzz::fs::create_directories(dir);
    return dir;
  }();
  const auto path = run_dir / "metrics.csv";
  const std::string_view input = fuzz::as_view(data, size);

  fuzz::write_file(path, input);
  fuzz::run([&] { train::read_csv_columns(path); });

  fuzz::write_file(path, input);
  bool resumed = false;
  fuzz::run([&] {
    train::CsvLog log(run_dir, kColumns, kResumeStep);
    log.append(kResumeStep, {{"loss", 0.5}, {"lr", 1e-4}});
    resumed = true;
  });
  if (!resumed) return 0;
  std::map<std::string, std::vector<double>> table;
  try {
    table = train::read_csv_columns(path);
  } catch (const Error& e) {
    fuzz::invariant_failed("a resumed metrics.csv reads back", e.what());
  }
  TRIG_FUZZ_ASSERT(table.size() == kColumns.size() + 1 && table.count("step") == 1, table.size(), " columns read back");
  const std::vector<double>& steps = table.at("step");
  TRIG_FUZZ_ASSERT(!steps.empty() && steps.back() == kResumeStep, "last step ", steps.empty() ? -1.0 : steps.back());
  for (size_t i = 0; i + 1 < steps.size(); ++i) {
    TRIG_FUZZ_ASSERT(steps[i] < kResumeStep, "row ", i + 1, " has step ", steps[i], " after resuming at ", kResumeStep);
  }
  for (const auto& [name, values] : table) {
    TRIG_FUZZ_ASSERT(values.size() == steps.size(), name, ": ", values.size(), " values for ", steps.size(), " rows");
  }
  TRIG_FUZZ_ASSERT(table.at("loss").back() == 0.5 && std::isnan(table.at("depth_conf").back()), "the appended row reads back as ",
                   table.at("loss").back(), ", ", table.at("depth_conf").back());
  return 0;
}
