#pragma once
// Helpers shared by the native dataset readers (nuscenes, kitti, openscene): scene-list files,
// strict reader-specific options (ReaderOptions.extra) and the scene selection they describe.

#include <cstdint>
#include <filesystem>
#include <set>
#include <string>
#include <vector>

#include "trig/data/scene.h"

namespace trig::data {
namespace reader_support {

// A scene-list file: one name per line; blank lines and '#' comments ignored; duplicate names,
// names containing whitespace and an empty list are errors naming the file and line.
std::vector<std::string> read_scene_list(const std::filesystem::path& path);

// ReaderOptions.extra with strict keys: each get_* marks the key as known; finish() throws a
// trig::Error naming the first unknown key (and the nearest known one).
class ExtraOptions {
 public:
  ExtraOptions(const ReaderOptions& options, std::string reader);
  std::string get_string(const std::string& key, const std::string& fallback);
  bool get_bool(const std::string& key, bool fallback);  // true/false/1/0/yes/no
  int64_t get_int(const std::string& key, int64_t fallback);
  bool has(const std::string& key) const;
  void finish() const;

 private:
  const ReaderOptions& options_;
  std::string reader_;
  std::set<std::string> known_;
};

// Which scenes to open: `split` (a list file), extra "scenes" (comma-separated names), extra
// "exclude" (comma-separated list files), extra "on_missing" (error|skip), and max_scenes.
struct SceneSelection {
  std::vector<std::string> wanted;  // empty = all
  std::set<std::string> excluded;
  bool skip_missing = false;
  int64_t max_scenes = 0;
  std::string reader, root;

  static SceneSelection parse(const ReaderOptions& options, ExtraOptions& extra, const std::string& reader);
  // `available` in dataset order -> the selected subset, in dataset order. A wanted scene that is
  // not available is an error (or, with on_missing=skip, logged and counted).
  std::vector<std::string> select(const std::vector<std::string>& available) const;
  // True when `name` could be selected (for readers that discover scenes lazily).
  bool wants(const std::string& name) const;
};

}  // namespace reader_support
}  // namespace trig::data
