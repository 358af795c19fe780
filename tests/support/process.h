#pragma once
// Test support for multi-process tests: a free loopback port, a child process started with a given
// environment and its output in a log file, and the environment of this process without the launcher
// variables (so that a test run inside torchrun / SLURM does not leak them into its children).

#include <sys/types.h>

#include <filesystem>
#include <string>
#include <vector>

namespace trig::test {

// A TCP port on 127.0.0.1 that was free a moment ago.
int free_port();

// "KEY=value" entries of this process's environment, without RANK, WORLD_SIZE, LOCAL_RANK, MASTER_*,
// SLURM_* and any key starting with one of `also_drop`.
std::vector<std::string> environment_without_launcher(const std::vector<std::string>& also_drop = {});

// posix_spawn of `exe` with argv = [exe, args...], envp = `env`, stdout and stderr to `log`.
// Returns the pid (-1 on failure, with a gtest failure recorded).
pid_t spawn_process(const std::string& exe, const std::vector<std::string>& args, const std::vector<std::string>& env,
                    const std::filesystem::path& log);

// This process's peak resident memory (VmHWM) in MB since the last reset_peak_rss(); reset_peak_rss()
// returns false where the kernel does not allow resetting it (the peak is then the process's).
bool reset_peak_rss();
double peak_rss_mb();

// The whole text file ("" when it does not exist).
std::string read_text(const std::filesystem::path& path);

}  // namespace trig::test
