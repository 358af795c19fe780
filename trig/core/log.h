#pragma once
// Logging: spdlog with a console sink (stderr) and an optional file sink. Every tool calls
// init_logging once; library code logs through trig::log() (or spdlog's default logger).

#include <spdlog/spdlog.h>

#include <string>

namespace trig {

struct LogOptions {
  std::string level = "info";  // trace | debug | info | warn | error | critical | off
  std::string file;            // empty: console only
};

// Installs the "trig" logger as spdlog's default. Throws trig::Error on an unknown level or an
// unwritable log file. Safe to call again (replaces the previous set-up).
void init_logging(const LogOptions& options);

// Parses a level name; throws trig::Error naming `what` (e.g. "--log-level") for unknown names.
spdlog::level::level_enum parse_log_level(const std::string& name, const std::string& what = "log level");

}  // namespace trig
