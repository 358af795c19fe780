#pragma once
// A one-line progress bar on stderr for the tools: [#####.....] k/n clips, views/s, ETA.

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <string>

namespace trig::tools {

class Progress {
 public:
  Progress(std::string label, int64_t total, std::string unit = "clips")
      : label_(std::move(label)), unit_(std::move(unit)), total_(total), start_(std::chrono::steady_clock::now()) {}
  void update(int64_t done, int64_t views) {
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    const int width = 30;
    const int filled = total_ > 0 ? static_cast<int>(width * done / total_) : width;
    const double rate = s > 0 ? static_cast<double>(views) / s : 0;
    const double eta = done > 0 ? s / static_cast<double>(done) * static_cast<double>(total_ - done) : 0;
    std::fprintf(stderr, "\r%s [%s%s] %lld/%lld %s  %.1f views/s  ETA %.0fs ", label_.c_str(), std::string(filled, '#').c_str(),
                 std::string(width - filled, '.').c_str(), static_cast<long long>(done), static_cast<long long>(total_), unit_.c_str(), rate, eta);
    if (done == total_) std::fprintf(stderr, "\n");
    std::fflush(stderr);
  }
  double seconds() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); }

 private:
  std::string label_, unit_;
  int64_t total_;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace trig::tools
