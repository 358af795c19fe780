#include "trig/data/datasets/reader_support.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <fstream>
#include <sstream>

#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/data/datasets/text.h"
#include "trig/io/file.h"

namespace fs = std::filesystem;

namespace trig::data {

namespace reader_support {

std::vector<std::string> read_scene_list(const fs::path& path) {
  const std::string file = path.string();
  std::error_code ec;
  TRIG_CHECK(fs::is_regular_file(path, ec), file, "", "scene-list file not found");
  std::istringstream in(io::read_file(path));
  std::vector<std::string> out;
  std::set<std::string> seen;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    if (const auto hash = line.find('#'); hash != std::string::npos) line.erase(hash);
    const auto first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos) continue;
    const auto last = line.find_last_not_of(" \t\r");
    const std::string name = line.substr(first, last - first + 1);
    const std::string where = "line " + std::to_string(number);
    TRIG_CHECK(name.find_first_of(" \t") == std::string::npos, file, where, "a scene name may not contain spaces: '", name,
               "'");
    TRIG_CHECK(seen.insert(name).second, file, where, "duplicate scene name '", name, "'");
    out.push_back(name);
  }
  TRIG_CHECK(!out.empty(), file, "", "the scene list is empty");
  return out;
}

ExtraOptions::ExtraOptions(const ReaderOptions& options, std::string reader) : options_(options), reader_(std::move(reader)) {}

bool ExtraOptions::has(const std::string& key) const { return options_.extra.count(key) != 0; }

std::string ExtraOptions::get_string(const std::string& key, const std::string& fallback) {
  known_.insert(key);
  const auto it = options_.extra.find(key);
  return it == options_.extra.end() ? fallback : it->second;
}

bool ExtraOptions::get_bool(const std::string& key, bool fallback) {
  known_.insert(key);
  const auto it = options_.extra.find(key);
  if (it == options_.extra.end()) return fallback;
  std::string v = it->second;
  std::transform(v.begin(), v.end(), v.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (v == "true" || v == "1" || v == "yes") return true;
  if (v == "false" || v == "0" || v == "no") return false;
  TRIG_FAIL(options_.root, key, "expected true or false for the ", reader_, " reader, got '", it->second, "'");
}

int64_t ExtraOptions::get_int(const std::string& key, int64_t fallback) {
  known_.insert(key);
  const auto it = options_.extra.find(key);
  if (it == options_.extra.end()) return fallback;
  const std::string& v = it->second;
  size_t used = 0;
  int64_t out = 0;
  try {
    out = std::stoll(v, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  TRIG_CHECK(used == v.size() && !v.empty(), options_.root, key, "expected an integer for the ", reader_, " reader, got '",
             v, "'");
  return out;
}

void ExtraOptions::finish() const {
  std::vector<std::string> known(known_.begin(), known_.end());
  for (const auto& [key, value] : options_.extra) {
    if (known_.count(key) != 0) continue;
    std::string list;
    for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
    const auto near = nearest_key(key, known);
    TRIG_FAIL(options_.root, key, "unknown option for the ", reader_, " reader",
              near.empty() ? std::string() : "; did you mean '" + near + "'?", " (known: ", list, ")");
  }
}

SceneSelection SceneSelection::parse(const ReaderOptions& options, ExtraOptions& extra, const std::string& reader) {
  SceneSelection s;
  s.reader = reader;
  s.root = options.root;
  s.max_scenes = options.max_scenes;
  TRIG_CHECK(options.max_scenes >= 0, options.root, "max_scenes", "must be >= 0, got ", options.max_scenes);
  std::set<std::string> seen;
  if (!options.split.empty()) {
    for (auto& name : read_scene_list(options.split)) {
      if (seen.insert(name).second) s.wanted.push_back(name);
    }
  }
  const std::string scenes = extra.get_string("scenes", "");
  std::stringstream ss(scenes);
  for (std::string name; std::getline(ss, name, ',');) {
    const auto first = name.find_first_not_of(" \t");
    if (first == std::string::npos) continue;
    name = name.substr(first, name.find_last_not_of(" \t") - first + 1);
    if (seen.insert(name).second) s.wanted.push_back(name);
  }
  std::stringstream excludes(extra.get_string("exclude", ""));
  for (std::string file; std::getline(excludes, file, ',');) {
    if (file.find_first_not_of(" \t") == std::string::npos) continue;
    for (auto& name : read_scene_list(file)) s.excluded.insert(name);
  }
  const std::string on_missing = extra.get_string("on_missing", "error");
  TRIG_CHECK(on_missing == "error" || on_missing == "skip", options.root, "on_missing", "must be 'error' or 'skip', got '",
             on_missing, "'");
  s.skip_missing = on_missing == "skip";
  return s;
}

bool SceneSelection::wants(const std::string& name) const {
  if (excluded.count(name) != 0) return false;
  return wanted.empty() || std::find(wanted.begin(), wanted.end(), name) != wanted.end();
}

std::vector<std::string> SceneSelection::select(const std::vector<std::string>& available) const {
  const std::set<std::string> have(available.begin(), available.end());
  std::vector<std::string> missing;
  for (const auto& name : wanted) {
    if (have.count(name) == 0 && excluded.count(name) == 0) missing.push_back(name);
  }
  if (!missing.empty()) {
    std::string list;
    for (size_t i = 0; i < missing.size() && i < 5; ++i) list += (i ? ", " : "") + missing[i];
    if (missing.size() > 5) list += ", ...";
    TRIG_CHECK(skip_missing, root, "split", missing.size(), " listed scene(s) are not in the ", reader,
               " data: ", list, " (set on_missing=skip to skip them)");
    spdlog::warn("{} reader: skipping {} listed scene(s) absent from {}: {}", reader, missing.size(), root, list);
  }
  std::vector<std::string> out;
  for (const auto& name : available) {
    if (!wants(name)) continue;
    out.push_back(name);
  }
  if (max_scenes > 0 && static_cast<int64_t>(out.size()) > max_scenes) out.resize(static_cast<size_t>(max_scenes));
  return out;
}

}  // namespace reader_support

}  // namespace trig::data
