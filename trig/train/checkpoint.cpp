#include "trig/train/checkpoint.h"

#include <nlohmann/json.hpp>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <limits>
#include <regex>
#include <type_traits>

#include "trig/core/error.h"
#include "trig/io/json.h"
#include "trig/io/file.h"

namespace trig::train {
namespace fs = std::filesystem;
namespace {

constexpr int kFormatVersion = 1;

std::string optimizer_file(size_t rank, size_t world) {
  if (world == 1) return "optimizer.safetensors";
  return "optimizer.rank" + std::to_string(rank) + "-of-" + std::to_string(world) + ".safetensors";
}

// Step of a complete checkpoint folder name, or -1.
int64_t step_of(const std::string& name) {
  static const std::regex re("step_([0-9]{8,18})");  // 18 digits: always within int64
  std::smatch m;
  if (!std::regex_match(name, m, re)) return -1;
  return std::stoll(m[1].str());
}

bool is_temp(const std::string& name) { return name.rfind("step_", 0) == 0 && name.find(".tmp-") != std::string::npos; }

template <class T>
T json_get(const nlohmann::json& j, const char* key, const std::string& file) {
  TRIG_CHECK(j.contains(key), file, key, "missing");
  if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) {
    // get<int64_t>() would truncate a float, or take 1e20 out of range (found by fuzz_trainer_state_json).
    const int64_t v = io::json_integer(j.at(key), file, key);
    TRIG_CHECK(v >= std::numeric_limits<T>::min() && v <= std::numeric_limits<T>::max(), file, key, "integer ", v,
               " is out of range");
    return static_cast<T>(v);
  } else {
    try {
      return j.at(key).get<T>();
    } catch (const nlohmann::json::exception& e) {
      TRIG_FAIL(file, key, "wrong type: ", e.what());
    }
  }
}

}  // namespace

std::string checkpoint_name(int64_t step) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "step_%08lld", static_cast<long long>(step));
  return buf;
}

fs::path write_checkpoint(const fs::path& checkpoints_dir, const CheckpointContents& c,
                          const std::function<void(const std::string&)>& after_file) {
  TRIG_CHECK(!c.optimizer.empty(), checkpoints_dir.string(), "optimizer", "no optimizer state to save");
  fs::create_directories(checkpoints_dir);
  const fs::path final_dir = checkpoints_dir / checkpoint_name(c.state.step);
  const fs::path tmp = checkpoints_dir / (checkpoint_name(c.state.step) + ".tmp-" + std::to_string(::getpid()));
  std::error_code ec;
  fs::remove_all(tmp, ec);
  fs::create_directories(tmp);
  auto done = [&](const std::string& name) {
    if (after_file) after_file(name);
  };
  try {
    // Each file is written atomically and fsynced (io::write_file_atomic).
    io::save_safetensors(tmp / "model.safetensors", c.model, {{"format", "trig-checkpoint"}});
    done("model.safetensors");
    if (!c.train_weights.empty()) {
      io::save_safetensors(tmp / "train_weights.safetensors", c.train_weights, {{"format", "trig-checkpoint"}});
      done("train_weights.safetensors");
    }
    for (size_t r = 0; r < c.optimizer.size(); ++r) {
      io::save_safetensors(tmp / optimizer_file(r, c.optimizer.size()), c.optimizer[r]);
      done(optimizer_file(r, c.optimizer.size()));
    }
    io::save_safetensors(tmp / "rng.safetensors", {{"cpu", c.rng.contiguous()}});
    done("rng.safetensors");
    io::write_file_atomic(tmp / "config.yaml", c.config_yaml);
    done("config.yaml");
    nlohmann::json j;
    j["format_version"] = kFormatVersion;
    j["step"] = c.state.step;
    j["samples"] = c.state.samples;
    j["skipped_steps"] = c.state.skipped_steps;
    j["nonfinite_in_a_row"] = c.state.nonfinite_in_a_row;
    j["total_steps"] = c.state.total_steps;
    j["world_size"] = c.state.world_size;
    j["zero1"] = c.state.zero1;
    j["optimizer_shards"] = c.optimizer.size();
    j["elapsed_seconds"] = c.state.elapsed_seconds;
    io::write_file_atomic(tmp / "trainer_state.json", j.dump(2) + "\n");
    done("trainer_state.json");
    io::fsync_directory(tmp);
    // An older checkpoint of the same step (a rerun) is replaced as a whole.
    if (fs::exists(final_dir)) fs::remove_all(final_dir);
    fs::rename(tmp, final_dir);
    io::fsync_directory(checkpoints_dir);
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }
  return final_dir;
}

CheckpointContents read_checkpoint(const fs::path& folder) {
  TRIG_CHECK(fs::is_directory(folder), folder.string(), "", "is not a checkpoint folder");
  CheckpointContents c;
  const auto state_file = folder / "trainer_state.json";
  const nlohmann::json j = io::parse_json(io::read_file(state_file), state_file.string());
  TRIG_CHECK(j.is_object(), state_file.string(), "", "expected a JSON object");
  const auto f = state_file.string();
  const int version = json_get<int>(j, "format_version", f);
  TRIG_CHECK(version == kFormatVersion, f, "format_version", "unsupported version ", version, " (this build reads ", kFormatVersion, ")");
  c.state.step = json_get<int64_t>(j, "step", f);
  c.state.samples = json_get<int64_t>(j, "samples", f);
  c.state.skipped_steps = json_get<int64_t>(j, "skipped_steps", f);
  c.state.nonfinite_in_a_row = json_get<int64_t>(j, "nonfinite_in_a_row", f);
  c.state.total_steps = json_get<int64_t>(j, "total_steps", f);
  c.state.world_size = json_get<int64_t>(j, "world_size", f);
  c.state.zero1 = json_get<bool>(j, "zero1", f);
  c.state.elapsed_seconds = json_get<double>(j, "elapsed_seconds", f);
  const auto shards = json_get<int64_t>(j, "optimizer_shards", f);
  TRIG_CHECK(c.state.step >= 0 && c.state.samples >= 0 && shards >= 1, f, "step", "negative step / samples or no optimizer shard");
  TRIG_CHECK(step_of(folder.filename().string()) < 0 || step_of(folder.filename().string()) == c.state.step, f, "step",
             "step ", c.state.step, " does not match the folder name ", folder.filename().string());

  c.model = io::SafetensorsFile::open(folder / "model.safetensors").load_all();
  if (fs::exists(folder / "train_weights.safetensors"))
    c.train_weights = io::SafetensorsFile::open(folder / "train_weights.safetensors").load_all();
  for (int64_t r = 0; r < shards; ++r)
    c.optimizer.push_back(io::SafetensorsFile::open(folder / optimizer_file(static_cast<size_t>(r), static_cast<size_t>(shards))).load_all());
  const auto rng = io::SafetensorsFile::open(folder / "rng.safetensors").load_all();
  const auto* cpu = io::find_tensor(rng, "cpu");
  TRIG_CHECK(cpu && cpu->scalar_type() == at::kByte, (folder / "rng.safetensors").string(), "cpu", "missing or not uint8");
  c.rng = cpu->clone();
  c.config_yaml = io::read_file(folder / "config.yaml");
  return c;
}

std::optional<fs::path> latest_checkpoint(const fs::path& checkpoints_dir) {
  std::error_code ec;
  if (!fs::is_directory(checkpoints_dir, ec)) return std::nullopt;
  std::optional<fs::path> best;
  int64_t best_step = -1;
  for (const auto& e : fs::directory_iterator(checkpoints_dir)) {
    const int64_t s = step_of(e.path().filename().string());
    if (s > best_step && e.is_directory() && fs::exists(e.path() / "trainer_state.json")) {
      best_step = s;
      best = e.path();
    }
  }
  return best;
}

void prune_checkpoints(const fs::path& checkpoints_dir, int64_t keep) {
  std::error_code ec;
  if (!fs::is_directory(checkpoints_dir, ec)) return;
  std::vector<std::pair<int64_t, fs::path>> complete;
  for (const auto& e : fs::directory_iterator(checkpoints_dir)) {
    const auto name = e.path().filename().string();
    if (is_temp(name)) {
      // A temp folder of a writer that is gone (a killed run); ours are renamed before we get here.
      long pid = 0;
      try {
        pid = std::stol(name.substr(name.find(".tmp-") + 5));
      } catch (const std::exception&) {
        pid = 0;  // not ours to judge: leave it
      }
      if (pid > 0 && pid != ::getpid() && ::kill(static_cast<pid_t>(pid), 0) != 0) fs::remove_all(e.path(), ec);
      continue;
    }
    const int64_t s = step_of(name);
    if (s >= 0 && e.is_directory()) complete.emplace_back(s, e.path());
  }
  if (keep <= 0 || static_cast<int64_t>(complete.size()) <= keep) return;
  std::sort(complete.begin(), complete.end());
  for (size_t i = 0; i + static_cast<size_t>(keep) < complete.size(); ++i) fs::remove_all(complete[i].second, ec);
}

}  // namespace trig::train
