#pragma once
// The one CLI layer shared by every tool: common flags (--threads, --device, --log-level,
// --log-file, --keep-freed-memory), runtime set-up, and the error boundary at main (one clear line,
// non-zero exit).

#include <CLI/CLI.hpp>

#include <functional>
#include <string>

#include "trig/core/runtime.h"

namespace trig::tools {

struct CommonArgs {
  int threads = 0;
  std::string device = "cpu";
  std::string log_level = "info";
  std::string log_file;
  bool keep_freed_memory = false;  // --keep-freed-memory (RuntimeOptions::keep_freed_memory)
};

// Adds --threads, --device, --log-level, --log-file and --keep-freed-memory to `app`.
void add_common_options(CLI::App& app, CommonArgs& args);

// Parses argv, sets up logging and the runtime, then calls `body(device)`. Every exception is caught
// here and printed as one line "<tool>: error: ..."; returns the process exit code.
int run_tool(CLI::App& app, CommonArgs& args, int argc, char** argv, const std::function<int(c10::Device)>& body);

}  // namespace trig::tools
