#pragma once
// Test support: where ../shared (golden outputs, dataset fixtures) lives, and a scratch folder.
// Tests that need ../shared call TRIG_REQUIRE_SHARED(path) and are skipped with a clear message on
// a user's clone, where it is absent.

#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "trig/core/error.h"

namespace trig::test {

// $TRIG_SHARED_DIR (set by CTest from the CMake cache) or ../shared next to the source tree.
std::filesystem::path shared_dir();

// The project's source tree (configs/ etc.).
std::filesystem::path source_dir();

// shared_dir()/relative, or an empty path when it does not exist.
std::filesystem::path shared_path(const std::string& relative);

// A fresh, empty folder under the system temp dir, unique per test; removed by the destructor.
class ScratchDir {
 public:
  ScratchDir();
  ~ScratchDir();
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

// Writes bytes to a file (for corrupted-input tests).
void write_bytes(const std::filesystem::path& path, const std::string& bytes);

// Expects `fn` to throw a trig::Error whose message names `file` and contains `word`.
template <class Fn>
void expect_error(Fn&& fn, const std::string& file, const std::string& word) {
  try {
    fn();
    ADD_FAILURE() << "expected a trig::Error containing '" << word << "'";
  } catch (const trig::Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(file), std::string::npos) << "error does not name the file: " << what;
    EXPECT_NE(what.find(word), std::string::npos) << "error does not mention '" << word << "': " << what;
  }
}
std::string read_bytes(const std::filesystem::path& path);

}  // namespace trig::test

#define TRIG_REQUIRE_SHARED(var, relative)                                                     \
  const std::filesystem::path var = ::trig::test::shared_path(relative);                      \
  if (var.empty()) {                                                                           \
    GTEST_SKIP() << "needs ../shared/" << (relative)                                           \
                 << " (golden data and fixtures are not part of a clone; set TRIG_SHARED_DIR)"; \
  }
