#include "trig/data/loader.h"

#include <spdlog/spdlog.h>

#include "trig/core/error.h"

namespace trig::data {

void LoaderOptions::check() const {
  TRIG_CHECK(workers >= 1, "", "workers", "must be >= 1, got ", workers);
  TRIG_CHECK(prefetch >= 1, "", "prefetch", "must be >= 1, got ", prefetch);
}

ClipLoader::ClipLoader(std::function<Clip(int64_t)> produce, int64_t count, LoaderOptions options, int64_t first)
    : produce_(std::move(produce)), count_(count), options_(options), next_to_claim_(first), next_to_return_(first) {
  options_.check();
  for (int64_t i = 0; i < options_.workers; ++i) threads_.emplace_back([this] { work(); });
}

ClipLoader::~ClipLoader() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  space_.notify_all();
  ready_.notify_all();
  for (auto& t : threads_) t.join();
}

void ClipLoader::work() {
  while (true) {
    int64_t index;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      // Claim the next index only inside the prefetch window (bounded memory).
      space_.wait(lock, [&] {
        return stop_ || (next_to_claim_ < next_to_return_ + options_.prefetch && (count_ < 0 || next_to_claim_ < count_));
      });
      if (stop_) return;
      index = next_to_claim_++;
    }
    std::optional<Clip> clip;
    std::exception_ptr error;
    try {
      clip = produce_(index);
    } catch (...) {
      error = std::current_exception();
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (error && options_.skip_bad_samples) {
        ++skipped_;
        try {
          std::rethrow_exception(error);
        } catch (const std::exception& e) {
          spdlog::warn("skipping sample {} ({} skipped so far): {}", index, skipped_, e.what());
        } catch (...) {
          spdlog::warn("skipping sample {} ({} skipped so far)", index, skipped_);
        }
        done_[index] = std::nullopt;
      } else if (error) {
        errors_[index] = error;
      } else {
        done_[index] = std::move(clip);
      }
    }
    ready_.notify_all();
  }
}

std::optional<Clip> ClipLoader::next() {
  std::unique_lock<std::mutex> lock(mutex_);
  while (true) {
    if (count_ >= 0 && next_to_return_ >= count_) return std::nullopt;
    ready_.wait(lock, [&] { return done_.count(next_to_return_) || errors_.count(next_to_return_); });
    const int64_t index = next_to_return_++;
    space_.notify_all();
    if (const auto e = errors_.find(index); e != errors_.end()) {
      auto error = e->second;
      errors_.erase(e);
      std::rethrow_exception(error);
    }
    auto node = done_.extract(index);
    if (node.mapped()) return std::move(node.mapped());
    // A skipped sample: move on to the next index.
  }
}

int64_t ClipLoader::position() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return next_to_return_;
}

int64_t ClipLoader::skipped() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return skipped_;
}

}  // namespace trig::data
