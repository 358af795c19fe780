#pragma once
// A threaded clip loader (DESIGN §5.5): N worker threads produce samples 0, 1, 2, … into a bounded
// prefetch window; `next()` returns them strictly in index order, so the stream depends on the
// sampler's seed alone, never on the number of workers or their timing.
//
// A failing sample is an error carrying its dataset/scene/frame, rethrown by `next()` at that index.
// With skip_bad_samples, the sample is dropped instead, counted, and logged with the reason.
// The destructor stops the workers and joins them (clean shutdown, also while they wait).

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <exception>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include "trig/data/scene.h"

namespace trig::data {

struct LoaderOptions {
  int64_t workers = 2;
  int64_t prefetch = 4;  // samples produced ahead of the consumer
  bool skip_bad_samples = false;
  template <class V>
  void visit(V&& v) {
    v("workers", workers);
    v("prefetch", prefetch);
    v("skip_bad_samples", skip_bad_samples);
  }
  void check() const;
};

class ClipLoader {
 public:
  // produce(k) makes sample k (called from worker threads, concurrently for different k).
  // `count` samples in all; -1 = endless. `first` is the index to start at (resuming a run).
  ClipLoader(std::function<Clip(int64_t)> produce, int64_t count, LoaderOptions options, int64_t first = 0);
  ~ClipLoader();
  ClipLoader(const ClipLoader&) = delete;
  ClipLoader& operator=(const ClipLoader&) = delete;

  // The next sample in index order; std::nullopt when all `count` samples are done.
  std::optional<Clip> next();
  // Index of the next sample next() will consider (the resume position).
  int64_t position() const;
  int64_t skipped() const;

 private:
  void work();

  std::function<Clip(int64_t)> produce_;
  int64_t count_;
  LoaderOptions options_;
  mutable std::mutex mutex_;
  std::condition_variable ready_, space_;
  int64_t next_to_claim_, next_to_return_;
  std::map<int64_t, std::optional<Clip>> done_;  // nullopt = skipped
  std::map<int64_t, std::exception_ptr> errors_;
  int64_t skipped_ = 0;
  bool stop_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace trig::data
