#include "trig/train/distributed.h"

#include <ATen/ATen.h>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#ifdef TRIG_WITH_C10D_GLOO
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#endif
#ifdef TRIG_WITH_C10D_NCCL
#include <c10/cuda/CUDAFunctions.h>
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <dlfcn.h>
#include <netdb.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <condition_variable>
#include <cerrno>
#include <cstring>
#include <exception>
#include <charconv>
#include <cstdlib>
#include <functional>
#include <limits>
#include <mutex>
#include <optional>
#include <thread>
#include <utility>

#include "trig/core/error.h"

namespace trig::train {

// ---------------------------------------------------------------------------------------------------
// Environment

namespace {

using Lookup = std::function<std::optional<std::string>(const std::string&)>;

struct Variable {
  std::string name;  // the variable the value came from, for error messages
  int64_t value = 0;
};

std::optional<Variable> read_int(const Lookup& lookup, const std::string& name, int64_t lo, int64_t hi) {
  const auto text = lookup(name);
  if (!text) return std::nullopt;
  int64_t value = 0;
  const char* begin = text->data();
  const char* end = begin + text->size();
  const auto [ptr, ec] = std::from_chars(begin, end, value);
  TRIG_CHECK(!text->empty() && ec == std::errc() && ptr == end, "", name,
             "environment variable is not an integer: '", *text, "'");
  TRIG_CHECK(value >= lo && value <= hi, "", name, "must be in [", lo, ", ", hi, "], got ", value);
  return Variable{name, value};
}

// torchrun's variable, else srun's.
std::optional<Variable> read_int(const Lookup& lookup, const std::string& name, const std::string& slurm_name,
                                 int64_t lo, int64_t hi) {
  if (auto v = read_int(lookup, name, lo, hi)) return v;
  return read_int(lookup, slurm_name, lo, hi);
}

DistributedEnv parse_environment(const Lookup& lookup) {
  constexpr int64_t kMax = std::numeric_limits<int32_t>::max();  // c10d takes ranks as int
  DistributedEnv env;
  const auto rank = read_int(lookup, "RANK", "SLURM_PROCID", 0, kMax);
  const auto world = read_int(lookup, "WORLD_SIZE", "SLURM_NTASKS", 1, kMax);
  // A lone rank or world size is a broken launch; guessing the other would hang or split the job.
  TRIG_CHECK(rank || !world, "", "RANK", "is unset (nor SLURM_PROCID) but ", world ? world->name : "", "=",
             world ? world->value : 0, " is set; set both or neither");
  TRIG_CHECK(world || !rank, "", "WORLD_SIZE", "is unset (nor SLURM_NTASKS) but ", rank ? rank->name : "", "=",
             rank ? rank->value : 0, " is set; set both or neither");
  if (rank) {
    TRIG_CHECK(rank->value < world->value, "", rank->name, rank->value, " is not below ", world->name, "=",
               world->value);
    env.rank = rank->value;
    env.world_size = world->value;
  }
  if (const auto local = read_int(lookup, "LOCAL_RANK", "SLURM_LOCALID", 0, kMax)) {
    TRIG_CHECK(local->value < env.world_size, "", local->name, local->value, " is not below the world size ",
               env.world_size);
    env.local_rank = local->value;
  }
  if (const auto addr = lookup("MASTER_ADDR")) {
    TRIG_CHECK(!addr->empty() && addr->find_first_of(" \t\n") == std::string::npos, "", "MASTER_ADDR",
               "is not a host name or address: '", *addr, "'");
    env.master_addr = *addr;
  }
  if (const auto port = read_int(lookup, "MASTER_PORT", 1, 65535)) env.master_port = port->value;
  return env;
}

}  // namespace

DistributedEnv DistributedEnv::from_environment() {
  return parse_environment([](const std::string& name) -> std::optional<std::string> {
    const char* value = std::getenv(name.c_str());
    if (value == nullptr) return std::nullopt;
    return std::string(value);
  });
}

DistributedEnv DistributedEnv::from_variables(const std::map<std::string, std::string>& vars) {
  return parse_environment([&vars](const std::string& name) -> std::optional<std::string> {
    const auto it = vars.find(name);
    if (it == vars.end()) return std::nullopt;
    return it->second;
  });
}

// ---------------------------------------------------------------------------------------------------
// Backends: thin adapters over one c10d process group. Buffers handed to them are contiguous and on
// device(). Every call blocks until the collective is done or `timeout` has passed.

struct Communicator::Backend {
  virtual ~Backend() = default;
  virtual const char* name() const = 0;
  virtual c10::Device device() const = 0;
  virtual void all_reduce_sum(at::Tensor& buffer) = 0;
  virtual void broadcast(at::Tensor& buffer, int64_t root) = 0;
  // Returns the sum over ranks of input.chunk(world)[rank]; bucket_bytes bounds what a backend that
  // stages through memory of its own (the store) holds at once.
  virtual at::Tensor reduce_scatter_sum(at::Tensor& input, int64_t bucket_bytes) = 0;
  // outputs[r] receives rank r's input.
  virtual void all_gather(at::Tensor& input, std::vector<at::Tensor>& outputs) = 0;
  virtual void barrier() = 0;
  virtual int64_t store_keys() = 0;
  // Called before destruction when this rank ends cleanly (no failed collective, no exception in
  // flight): its peers may then see it gone without calling it dead.
  virtual void mark_clean_exit() {}
};

namespace {

// Shared by Gloo and NCCL. Templated on the concrete group because its base class changed between
// LibTorch versions (ProcessGroup in 1.13, Backend from 2.0) while these calls did not.
template <class Group>
class GroupBackend : public Communicator::Backend {
 public:
  GroupBackend(c10::intrusive_ptr<c10d::Store> store, c10::intrusive_ptr<Group> group, c10::Device device,
               std::chrono::milliseconds timeout)
      : store_(std::move(store)), group_(std::move(group)), device_(device), timeout_(timeout) {}
  ~GroupBackend() override {
    group_.reset();  // joins the group's threads while the store is still alive
    store_.reset();
  }

  c10::Device device() const override { return device_; }
  int64_t store_keys() override { return store_->getNumKeys(); }

  void all_reduce_sum(at::Tensor& buffer) override {
    std::vector<at::Tensor> tensors{buffer};
    c10d::AllreduceOptions opts;
    opts.reduceOp = c10d::ReduceOp::SUM;
    opts.timeout = timeout_;
    wait(group_->allreduce(tensors, opts));
  }

  void broadcast(at::Tensor& buffer, int64_t root) override {
    std::vector<at::Tensor> tensors{buffer};
    c10d::BroadcastOptions opts;
    opts.rootRank = root;
    opts.timeout = timeout_;
    wait(group_->broadcast(tensors, opts));
  }

  void all_gather(at::Tensor& input, std::vector<at::Tensor>& outputs) override {
    std::vector<std::vector<at::Tensor>> out{outputs};
    std::vector<at::Tensor> in{input};
    c10d::AllgatherOptions opts;
    opts.timeout = timeout_;
    wait(group_->allgather(out, in, opts));
  }

 protected:
  // Work::wait(timeout) throws when the work failed or did not finish in time.
  void wait(const c10::intrusive_ptr<c10d::Work>& work) { work->wait(timeout_); }

  c10::intrusive_ptr<c10d::Store> store_;
  c10::intrusive_ptr<Group> group_;
  c10::Device device_;
  std::chrono::milliseconds timeout_;
};

#ifdef TRIG_WITH_C10D_GLOO
class GlooBackend final : public GroupBackend<c10d::ProcessGroupGloo> {
 public:
  using GroupBackend::GroupBackend;
  const char* name() const override { return "gloo"; }

  // ProcessGroupGloo (1.13) does not implement reduce_scatter. An all-to-all of equal chunks sends every
  // rank exactly the chunk it owns from each peer (the same wire volume as a ring reduce-scatter); the
  // owner then sums the world_size received copies locally, in rank order.
  at::Tensor reduce_scatter_sum(at::Tensor& input, int64_t /*bucket_bytes*/) override {
    at::Tensor received = at::empty_like(input);
    std::vector<int64_t> equal_splits;  // empty = equal chunks
    c10d::AllToAllOptions opts;
    opts.timeout = timeout_;
    wait(group_->alltoall_base(received, input, equal_splits, equal_splits, opts));
    return received.view({group_->getSize(), -1}).sum(0);
  }

  void barrier() override {
    c10d::BarrierOptions opts;
    opts.timeout = timeout_;
    wait(group_->barrier(opts));
  }
};
#endif

#ifdef TRIG_WITH_C10D_NCCL
class NcclBackend final : public GroupBackend<c10d::ProcessGroupNCCL> {
 public:
  using GroupBackend::GroupBackend;
  const char* name() const override { return "nccl"; }

  at::Tensor reduce_scatter_sum(at::Tensor& input, int64_t /*bucket_bytes*/) override {
    at::Tensor output = at::empty({input.numel() / group_->getSize()}, input.options());
    c10d::ReduceScatterOptions opts;
    opts.reduceOp = c10d::ReduceOp::SUM;
    opts.timeout = timeout_;
    wait(group_->_reduce_scatter_base(output, input, opts));
    return output;
  }

  // ProcessGroupNCCL's barrier guesses the GPU from the rank; a one-element all-reduce on our device
  // synchronises the same way without the guess.
  void barrier() override {
    at::Tensor one = at::ones({1}, at::TensorOptions().dtype(at::kFloat).device(device_));
    all_reduce_sum(one);
  }
};
#endif

#ifndef TRIG_WITH_C10D_GLOO
// CPU collectives through the rendezvous store itself, for LibTorch builds without gloo's headers (the
// 2.x PyPI wheels ship none). Meant for tests and small CPU jobs; GPU training uses NCCL.
//
// Traffic like a ring: an all-reduce is a reduce-scatter (rank r posts chunk d of its buffer for its
// owner d ≠ r; the owner sums the W chunks in rank order, its own included locally, and deletes what it
// read) followed by an all-gather (the owner posts its summed chunk once; every other rank reads it), so
// the bytes through the server are about 2·(W−1)·N per all-reduce of N bytes, not W²·N, and no rank
// fetches its own piece. Every element is summed once, by its owner, so all ranks get the same bits.
//
// Liveness: every rank bumps a heartbeat counter in the store every kHeartbeat from a thread with its
// own connection, and marks itself done when it shuts down cleanly. A wait polls its key and, every
// kLivenessPoll, its peers' counters: a peer whose counter has not moved for `liveness` (and is not
// done) is dead, and the wait throws naming it, without waiting for the collective's timeout. A dead
// rank 0 takes the server with it: the peers' next store call fails at once.
class StoreBackend final : public Communicator::Backend {
 public:
  StoreBackend(c10::intrusive_ptr<c10d::Store> store, const DistributedEnv& env, std::chrono::milliseconds timeout,
               std::chrono::milliseconds liveness)
      : store_(std::move(store)), rank_(env.rank), world_(env.world_size), timeout_(timeout), liveness_(liveness) {
    c10d::TCPStoreOptions opts;
    opts.port = static_cast<std::uint16_t>(env.master_port);
    opts.isServer = false;
    opts.waitWorkers = false;
    opts.timeout = timeout;
    heartbeat_store_ = c10::make_intrusive<c10d::TCPStore>(env.master_addr, opts);
    const auto now = Clock::now();
    peers_.assign(static_cast<size_t>(world_), Peer{-1, now});
    heartbeat_store_->add(alive_key(rank_), 1);
    beat_ = std::make_shared<Beat>();
    beat_->store = heartbeat_store_;
    beat_->key = alive_key(rank_);
    heartbeat_ = std::thread([beat = beat_] { run_heartbeat(*beat); });
  }

  ~StoreBackend() override {
    {
      std::lock_guard<std::mutex> lock(beat_->mutex);
      beat_->stopping = true;
    }
    beat_->wake.notify_all();
    // The thread may be inside a network add (a server that is gone answers only at the store's
    // timeout): wait a few beats for it, then let it finish on its own; it owns what it uses.
    {
      std::unique_lock<std::mutex> lock(beat_->mutex);
      beat_->wake.wait_for(lock, 4 * kHeartbeat, [this] { return beat_->finished; });
    }
    if (heartbeat_.joinable()) {
      bool finished;
      {
        std::lock_guard<std::mutex> lock(beat_->mutex);
        finished = beat_->finished;
      }
      if (finished) {
        heartbeat_.join();
      } else {
        heartbeat_.detach();
      }
    }
    if (!clean_exit_) return;  // a rank that fails or throws stops beating: its peers call it dead
    try {
      heartbeat_store_->set(done_key(rank_), std::vector<uint8_t>{1});
    } catch (const std::exception&) {
      // The server (rank 0) is gone: nobody is left to tell.
    }
  }

  void mark_clean_exit() override { clean_exit_ = true; }

  const char* name() const override { return "store"; }
  c10::Device device() const override { return c10::Device(c10::kCPU); }

  void all_reduce_sum(at::Tensor& buffer) override {
    const std::string prefix = begin();
    const int64_t n = buffer.numel();
    const auto chunk = [&](int64_t r) { return buffer.narrow(0, n * r / world_, n * (r + 1) / world_ - n * r / world_); };
    for (int64_t dst = 0; dst < world_; ++dst) {
      if (dst != rank_) post(detail::cat(prefix, "rs/", rank_, "/", dst), chunk(dst), /*reader_deletes=*/true);
    }
    at::Tensor mine = chunk(rank_);
    at::Tensor sum = rank_ == 0 ? mine.clone() : fetch(detail::cat(prefix, "rs/0/", rank_), mine, true);
    for (int64_t src = 1; src < world_; ++src) {
      if (src == rank_) {
        sum.add_(mine);
      } else {
        sum.add_(fetch(detail::cat(prefix, "rs/", src, "/", rank_), mine, true));
      }
    }
    mine.copy_(sum);
    post(detail::cat(prefix, "ag/", rank_), mine);
    for (int64_t src = 0; src < world_; ++src) {
      if (src == rank_) continue;
      at::Tensor theirs = chunk(src);
      theirs.copy_(fetch(detail::cat(prefix, "ag/", src), theirs));
    }
    finish(prefix);
  }

  void broadcast(at::Tensor& buffer, int64_t root) override {
    const std::string prefix = begin();
    if (rank_ == root) {
      post(prefix + "root", buffer);
    } else {
      buffer.copy_(fetch(prefix + "root", buffer));
    }
    finish(prefix);
  }

  // In rounds of at most about one bucket over all peers' pieces, each round its own collective, so the
  // store never holds more than (W−1) × bucket_bytes of it (ZeRO-1's whole flat gradient otherwise).
  at::Tensor reduce_scatter_sum(at::Tensor& input, int64_t bucket_bytes) override {
    const int64_t chunk = input.numel() / world_;
    const int64_t step = std::max<int64_t>(1, bucket_bytes / static_cast<int64_t>(input.element_size()) / world_);
    at::Tensor out = at::empty({chunk}, input.options());
    int64_t offset = 0;
    do {
      const int64_t len = std::min(step, chunk - offset);
      const std::string prefix = begin();
      const auto piece = [&](int64_t r) { return input.narrow(0, r * chunk + offset, len); };
      for (int64_t dst = 0; dst < world_; ++dst) {
        if (dst != rank_) post(detail::cat(prefix, rank_, "/", dst), piece(dst), /*reader_deletes=*/true);
      }
      at::Tensor sum = out.narrow(0, offset, len);
      const at::Tensor mine = piece(rank_);
      for (int64_t src = 0; src < world_; ++src) {
        const at::Tensor part = src == rank_ ? mine : fetch(detail::cat(prefix, src, "/", rank_), mine, true);
        if (src == 0) {
          sum.copy_(part);
        } else {
          sum.add_(part);
        }
      }
      finish(prefix);
      offset += len;
    } while (offset < chunk);
    return out;
  }

  void all_gather(at::Tensor& input, std::vector<at::Tensor>& outputs) override {
    const std::string prefix = begin();
    post(prefix + std::to_string(rank_), input);
    for (int64_t r = 0; r < world_; ++r) {
      if (r == rank_) {
        outputs[r].copy_(input);
      } else {
        outputs[r].copy_(fetch(prefix + std::to_string(r), outputs[r]));
      }
    }
    finish(prefix);
  }

  void barrier() override { finish(begin()); }
  int64_t store_keys() override { return store_->getNumKeys(); }

 private:
  using Clock = std::chrono::steady_clock;
  // The store's libuv server refuses values above 8 MiB: larger buffers travel in pieces.
  static constexpr size_t kPieceBytes = 4 << 20;
  static constexpr std::chrono::milliseconds kHeartbeat{250};
  static constexpr std::chrono::milliseconds kLivenessPoll{250};

  struct Peer {
    int64_t beats;           // the last heartbeat count seen
    Clock::time_point seen;  // when it last changed
  };

  static std::string alive_key(int64_t r) { return detail::cat("trig/alive/", r); }
  static std::string done_key(int64_t r) { return detail::cat("trig/done/", r); }

  // The heartbeat thread's state, shared with it so that a thread stuck in a network call can outlive
  // the backend.
  struct Beat {
    c10::intrusive_ptr<c10d::Store> store;
    std::string key;
    std::mutex mutex;
    std::condition_variable wake;
    bool stopping = false, finished = false;
  };

  // Bumps the counter every kHeartbeat until stopped; the mutex is never held across the network call,
  // so stopping never waits for the store.
  static void run_heartbeat(Beat& beat) {
    std::unique_lock<std::mutex> lock(beat.mutex);
    while (!beat.wake.wait_for(lock, kHeartbeat, [&] { return beat.stopping; })) {
      lock.unlock();
      bool alive = true;
      try {
        beat.store->add(beat.key, 1);
      } catch (const std::exception&) {
        alive = false;  // the server is gone; the main thread's next store call reports it
      }
      lock.lock();
      if (!alive) break;
    }
    beat.finished = true;
    beat.wake.notify_all();
  }

  // Starts a collective. Every rank has passed the previous collective's barrier, so all its reads are
  // done: each rank removes what it posted for it, and rank 0 the barrier keys of the one before
  // (peers may still have been waiting on those until the previous barrier).
  std::string begin() {
    for (const auto& key : posted_) store_->deleteKey(key);
    posted_.clear();
    if (rank_ == 0) {
      for (const auto& key : old_barrier_keys_) store_->deleteKey(key);
    }
    old_barrier_keys_ = std::move(barrier_keys_);
    barrier_keys_.clear();
    deadline_ = Clock::now() + timeout_;  // the timeout bounds the whole collective, however many pieces
    return detail::cat("trig/store_backend/", seq_++, "/");
  }

  static size_t pieces(size_t bytes) { return std::max<size_t>(1, (bytes + kPieceBytes - 1) / kPieceBytes); }

  // reader_deletes: one reader, which removes each piece once read (fetch(..., true)); otherwise this
  // rank removes it at its next collective.
  void post(const std::string& key, const at::Tensor& t, bool reader_deletes = false) {
    const at::Tensor c = t.contiguous();
    const auto* data = static_cast<const uint8_t*>(c.data_ptr());
    const size_t bytes = c.nbytes();
    for (size_t i = 0; i < pieces(bytes); ++i) {
      const size_t begin = i * kPieceBytes, end = std::min(bytes, begin + kPieceBytes);
      const std::string name = detail::cat(key, "#", i);
      store_->set(name, std::vector<uint8_t>(data + begin, data + end));
      if (!reader_deletes) posted_.push_back(name);
    }
  }

  // The value under `key` as a tensor shaped like `like`, once a peer has set it.
  at::Tensor fetch(const std::string& key, const at::Tensor& like, bool erase = false) {
    at::Tensor t = at::empty(like.sizes(), like.options().device(c10::kCPU));
    auto* data = static_cast<uint8_t*>(t.data_ptr());
    const size_t bytes = t.nbytes();
    for (size_t i = 0; i < pieces(bytes); ++i) {
      const size_t begin = i * kPieceBytes, expected = std::min(bytes, begin + kPieceBytes) - begin;
      const std::string name = detail::cat(key, "#", i);
      wait_for(name);
      const std::vector<uint8_t> piece = store_->get(name);
      TORCH_CHECK(piece.size() == expected, "store backend: ", key, " piece ", i, " holds ", piece.size(),
                  " bytes, expected ", expected, " (ranks disagree on the collective's shape)");
      if (expected > 0) std::memcpy(data + begin, piece.data(), expected);
      if (erase) store_->deleteKey(name);
    }
    return t;
  }

  // Blocks until `key` exists: polls it (backing off from 20 µs to 2 ms) and, every kLivenessPoll, the
  // peers' heartbeats. Throws naming a dead peer, or the timeout.
  void wait_for(const std::string& key) {
    auto next_check = Clock::now() + kLivenessPoll;
    std::chrono::microseconds pause(20);
    while (!store_->check({key})) {
      const auto now = Clock::now();
      TORCH_CHECK(now < deadline_, "store backend: a collective took longer than ", timeout_.count(), " ms, waiting for ",
                  key, " (train.distributed.timeout_s); every peer is alive but one has stopped calling collectives");
      if (now >= next_check) {
        check_peers(key);
        next_check = now + kLivenessPoll;
      }
      std::this_thread::sleep_for(pause);
      pause = std::min(pause * 2, std::chrono::microseconds(2000));
    }
  }

  void check_peers(const std::string& key) {
    const auto now = Clock::now();
    for (int64_t r = 0; r < world_; ++r) {
      if (r == rank_) continue;
      Peer& peer = peers_[static_cast<size_t>(r)];
      const int64_t beats = store_->add(alive_key(r), 0);
      if (beats != peer.beats) {
        peer = Peer{beats, now};
        continue;
      }
      if (now - peer.seen < liveness_ || store_->check({done_key(r)}) || store_->check({key})) continue;
      TORCH_CHECK(false, "store backend: rank ", r, " has died (no heartbeat for ",
                  std::chrono::duration_cast<std::chrono::milliseconds>(now - peer.seen).count(),
                  " ms) while this rank waited for ", key);
    }
  }

  // Every collective ends in a barrier: the last rank to arrive sets "all", the others wait for it.
  // Rank 0 serves the store, so it leaves last: once a rank has left, it needs the store no more for
  // this collective, and rank 0 may exit.
  void finish(const std::string& prefix) {
    const std::string arrived = prefix + "arrived", all = prefix + "all", left = prefix + "left",
                      left_all = prefix + "left_all";
    barrier_keys_ = {arrived, all, left, left_all};
    if (store_->add(arrived, 1) == world_) {
      store_->set(all, std::vector<uint8_t>{1});
    } else {
      wait_for(all);
    }
    if (store_->add(left, 1) == world_) {
      store_->set(left_all, std::vector<uint8_t>{1});
    } else if (rank_ == 0) {
      wait_for(left_all);
    }
  }

  c10::intrusive_ptr<c10d::Store> store_;
  c10::intrusive_ptr<c10d::Store> heartbeat_store_;  // the heartbeat thread's own connection
  int64_t rank_ = 0;
  int64_t world_ = 1;
  std::chrono::milliseconds timeout_, liveness_;
  int64_t seq_ = 0;
  std::vector<std::string> posted_;                             // this collective's values
  std::vector<std::string> barrier_keys_, old_barrier_keys_;    // the last two collectives' barriers
  std::vector<Peer> peers_;
  Clock::time_point deadline_ = Clock::time_point::max();  // of the collective in progress
  std::shared_ptr<Beat> beat_;
  std::thread heartbeat_;
  bool clean_exit_ = false;
};
#endif

bool is_loopback(const std::string& addr) {
  return addr == "localhost" || addr.rfind("127.", 0) == 0 || addr == "::1";
}

// Whether something accepts TCP connections at addr:port, trying each resolved address for at most
// `wait`. Why it did not is written to `why`.
bool accepts_connections(const std::string& addr, int port, std::chrono::milliseconds wait, std::string& why) {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  const std::string service = std::to_string(port);
  if (const int rc = getaddrinfo(addr.c_str(), service.c_str(), &hints, &found); rc != 0) {
    why = detail::cat("cannot resolve ", addr, ": ", gai_strerror(rc));
    return false;
  }
  bool connected = false;
  why = "nothing accepts connections there";
  for (const addrinfo* a = found; a != nullptr && !connected; a = a->ai_next) {
    const int fd = socket(a->ai_family, a->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, a->ai_protocol);
    if (fd < 0) continue;
    int rc = connect(fd, a->ai_addr, a->ai_addrlen);
    if (rc != 0 && errno == EINPROGRESS) {
      pollfd p{fd, POLLOUT, 0};
      rc = poll(&p, 1, static_cast<int>(std::max<int64_t>(wait.count(), 1)));
      int error = 0;
      socklen_t len = sizeof error;
      rc = (rc == 1 && getsockopt(fd, SOL_SOCKET, SO_ERROR, &error, &len) == 0 && error == 0) ? 0 : -1;
      if (rc != 0 && error != 0) why = std::strerror(error);
    } else if (rc != 0) {
      why = std::strerror(errno);
    }
    connected = rc == 0;
    close(fd);
  }
  freeaddrinfo(found);
  return connected;
}

std::string describe(const std::exception& e) {
  if (const auto* c10_error = dynamic_cast<const c10::Error*>(&e)) return c10_error->what_without_backtrace();
  return e.what();
}

std::unique_ptr<Communicator::Backend> make_backend(const DistributedEnv& env, c10::Device device,
                                                    std::chrono::milliseconds timeout,
                                                    std::chrono::milliseconds liveness) {
  const std::string where = detail::cat("rank ", env.rank, " of ", env.world_size);
#ifndef TRIG_WITH_C10D_NCCL
  // Staging CUDA gradients through the CPU would run, slowly and quietly: a CUDA job needs NCCL.
  TRIG_CHECK(!device.is_cuda(), "", "distributed", where, " on ", device.str(),
             ": this build has no ProcessGroupNCCL (nccl.h was not found at configure time; see "
             "docs/distributed.md, \"NCCL\"), and multi-process CUDA training needs it; rebuild with the "
             "venv's nvidia-nccl package present, or train on --device cpu");
#endif
  const std::string at_addr = detail::cat(env.master_addr, ":", env.master_port);

  // A write to a peer that has just died raises SIGPIPE, whose default action kills this rank before
  // the collective can fail with an error (Gloo's TCP pairs write without MSG_NOSIGNAL). Python ignores
  // SIGPIPE at start-up, which is what c10d assumes; a C++ host must do the same. Only the default
  // action is replaced: a handler the application installed is kept.
  struct sigaction current {};
  if (sigaction(SIGPIPE, nullptr, &current) == 0 && current.sa_handler == SIG_DFL) signal(SIGPIPE, SIG_IGN);

  // c10d 1.13 stops retrying a refused connection (rank 0 not listening yet) about a second before its
  // timeout, so at once for short timeouts: retry until our own deadline.
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  c10::intrusive_ptr<c10d::Store> store;
  while (!store) {
    const auto remaining =
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    // c10d 2.x's client backs off between refused connections by a random delay that can exceed the
    // timeout (3.7 s seen against 1 s): wait for a listener here, against our deadline, and let c10d
    // connect only to a server that is up.
    if (env.rank != 0) {
      std::string why;
      if (!accepts_connections(env.master_addr, static_cast<int>(env.master_port),
                               std::min(remaining, std::chrono::milliseconds(200)), why)) {
        TRIG_CHECK(deadline - std::chrono::steady_clock::now() > std::chrono::milliseconds(50), "", "rendezvous",
                   where, ": cannot reach the rendezvous at ", at_addr, " within ", timeout.count(), " ms: ", why);
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
        continue;
      }
    }
    try {
      c10d::TCPStoreOptions opts;
      opts.port = static_cast<std::uint16_t>(env.master_port);
      opts.isServer = env.rank == 0;
      opts.numWorkers = static_cast<std::size_t>(env.world_size);
      opts.waitWorkers = false;  // counted below: c10d 1.13's own wait gives up silently at the timeout
      opts.timeout = std::max(remaining, std::chrono::milliseconds(1));
      store = c10::make_intrusive<c10d::TCPStore>(env.master_addr, opts);
    } catch (const std::exception& e) {
      TRIG_CHECK(deadline - std::chrono::steady_clock::now() > std::chrono::milliseconds(50), "", "rendezvous", where, ": cannot reach the rendezvous at ",
                 at_addr, " within ", timeout.count(), " ms: ", describe(e));
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
  store->setTimeout(timeout);  // later store operations (the process group's set-up) get the full timeout
  // Every rank counts itself in and waits for the rest, so that a missing rank is reported as such (and
  // rank 0's store outlives every client's first contact).
  int64_t joined = 0;
  try {
    store->add("trig/joined", 1);
    while ((joined = store->add("trig/joined", 0)) < env.world_size &&
           std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  } catch (const std::exception& e) {
    TRIG_FAIL("", "rendezvous", where, ": lost the rendezvous at ", at_addr, ": ", describe(e));
  }
  TRIG_CHECK(joined >= env.world_size, "", "rendezvous", where, ": only ", joined, " of ", env.world_size,
             " ranks reached the rendezvous at ", at_addr, " within ", timeout.count(), " ms");

  try {
#ifdef TRIG_WITH_C10D_NCCL
    if (device.is_cuda()) {
      // Without blocking wait, ProcessGroupNCCL's wait() returns at once and a dead peer is only noticed
      // by its watchdog; with it, wait(timeout) blocks and throws. An explicit user setting wins.
      setenv("NCCL_BLOCKING_WAIT", "1", 0);
      setenv("TORCH_NCCL_BLOCKING_WAIT", "1", 0);
      const c10::Device gpu(c10::kCUDA, device.has_index()
                                            ? device.index()
                                            : static_cast<c10::DeviceIndex>(env.local_rank % c10::cuda::device_count()));
      auto opts = c10d::ProcessGroupNCCL::Options::create();
      opts->timeout = timeout;
      auto group = c10::make_intrusive<c10d::ProcessGroupNCCL>(store, static_cast<int>(env.rank),
                                                               static_cast<int>(env.world_size), opts);
      return std::make_unique<NcclBackend>(store, group, gpu, timeout);
    }
#endif
#ifdef TRIG_WITH_C10D_GLOO
    auto opts = c10d::ProcessGroupGloo::Options::create(timeout);
    // Loopback jobs bind to loopback: the host name may resolve to an address peers cannot reach.
    if (const char* ifname = std::getenv("GLOO_SOCKET_IFNAME"); ifname != nullptr && *ifname != '\0') {
      opts->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
    } else if (is_loopback(env.master_addr)) {
      opts->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
    } else {
      opts->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    }
    auto group = c10::make_intrusive<c10d::ProcessGroupGloo>(store, static_cast<int>(env.rank),
                                                             static_cast<int>(env.world_size), opts);
    return std::make_unique<GlooBackend>(store, group, c10::Device(c10::kCPU), timeout);
#else
    return std::make_unique<StoreBackend>(store, env, timeout, liveness);
#endif
  } catch (const std::exception& e) {
    TRIG_FAIL("", "rendezvous", where, ": could not connect the process group through ", at_addr, " within ",
              timeout.count(), " ms: ", describe(e));
  }
  TRIG_FAIL("", "distributed", where, ": no backend");  // unreachable: the checks above return or throw
}

int64_t total_bytes(const std::vector<at::Tensor>& tensors) {
  int64_t bytes = 0;
  for (const auto& t : tensors) bytes += static_cast<int64_t>(t.nbytes());
  return bytes;
}

void check_defined(const std::vector<at::Tensor>& tensors, const char* op) {
  for (size_t i = 0; i < tensors.size(); ++i) TORCH_CHECK(tensors[i].defined(), op, ": tensor ", i, " is undefined");
}

}  // namespace

// ---------------------------------------------------------------------------------------------------
// NCCL versions

namespace {
// NCCL encodes 2.x versions as major*10000 + minor*100 + patch (nccl.h, NCCL_VERSION).
std::string nccl_version_text(int code) {
  return detail::cat(code / 10000, ".", (code % 10000) / 100, ".", code % 100);
}
}  // namespace

NcclVersions nccl_versions() {
  NcclVersions v;
#ifdef TRIG_WITH_C10D_NCCL
  v.header = nccl_version_text(NCCL_VERSION_CODE);
#endif
  // libtorch_cuda links libnccl: where it is loaded, its symbol is in the global scope.
  using GetVersion = int (*)(int*);
  if (auto* get = reinterpret_cast<GetVersion>(dlsym(RTLD_DEFAULT, "ncclGetVersion"))) {
    int code = 0;
    if (get(&code) == 0 && code > 0) v.runtime = nccl_version_text(code);
  }
  return v;
}

// ---------------------------------------------------------------------------------------------------
// Communicator

Communicator::Communicator(int64_t rank, int64_t world_size, c10::Device device, std::chrono::milliseconds timeout)
    : rank_(rank), world_size_(world_size), device_(device), timeout_(timeout) {}

Communicator::~Communicator() {
  // Unwinding from an exception (a rank that throws) is not a clean exit, even if no collective failed.
  if (backend_ && !failed_ && std::uncaught_exceptions() == 0) backend_->mark_clean_exit();
}

std::shared_ptr<Communicator> Communicator::create(const DistributedEnv& env, c10::Device device,
                                                   std::chrono::milliseconds timeout, bool backend_for_one_rank,
                                                   std::chrono::milliseconds liveness) {
  TRIG_CHECK(env.world_size >= 1, "", "WORLD_SIZE", "must be >= 1, got ", env.world_size);
  TRIG_CHECK(env.rank >= 0 && env.rank < env.world_size, "", "RANK", env.rank, " is not in [0, ", env.world_size,
             ")");
  TRIG_CHECK(env.master_port >= 1 && env.master_port <= 65535, "", "MASTER_PORT", "must be in [1, 65535], got ",
             env.master_port);
  TRIG_CHECK(timeout.count() > 0, "", "timeout", "must be > 0 ms, got ", timeout.count());
  TRIG_CHECK(liveness.count() > 0, "", "liveness", "must be > 0 ms, got ", liveness.count());
  TRIG_CHECK(device.is_cpu() || device.is_cuda(), "", "device", device.str(), " is not supported (cpu or cuda)");
  std::shared_ptr<Communicator> comm(new Communicator(env.rank, env.world_size, device, timeout));
  if (env.world_size > 1 || backend_for_one_rank) comm->backend_ = make_backend(env, device, timeout, liveness);
  return comm;
}

std::string Communicator::backend_name() const { return backend_ ? backend_->name() : "none"; }

int64_t Communicator::store_keys() const { return backend_ ? backend_->store_keys() : -1; }

template <class Fn>
void Communicator::run(const char* op, Fn&& fn) {
  TRIG_CHECK(!failed_, "", op, "rank ", rank_, " of ", world_size_,
             ": the communicator is unusable after an earlier failed collective");
  try {
    fn();
  } catch (const std::exception& e) {
    failed_ = true;
    TRIG_FAIL("", op, "rank ", rank_, " of ", world_size_, " (", backend_->name(), ", timeout ", timeout_.count(),
              " ms): collective failed; a peer has likely died or stopped calling collectives: ", describe(e));
  }
}

template <class Fn>
void Communicator::for_each_bucket(std::vector<at::Tensor>& tensors, int64_t bucket_bytes, const char* op, Fn&& fn) {
  const c10::Device dev = backend_->device();
  // Flat contiguous work tensors on the backend's device; they alias the caller's tensors unless a copy
  // was needed (other device, not contiguous), and then are copied back at the end.
  std::vector<at::Tensor> flats(tensors.size());
  for (size_t i = 0; i < tensors.size(); ++i) flats[i] = tensors[i].to(dev).contiguous().view(-1);

  // Group by dtype in order of first appearance: every rank derives the same buckets from the same list.
  std::vector<std::pair<at::ScalarType, std::vector<size_t>>> groups;
  for (size_t i = 0; i < flats.size(); ++i) {
    const auto dtype = flats[i].scalar_type();
    auto it = std::find_if(groups.begin(), groups.end(), [&](const auto& g) { return g.first == dtype; });
    if (it == groups.end()) it = groups.insert(groups.end(), {dtype, {}});
    it->second.push_back(i);
  }

  struct Piece {
    size_t index;
    int64_t offset, length;
  };
  for (const auto& [dtype, indices] : groups) {
    const int64_t capacity = std::max<int64_t>(1, bucket_bytes / static_cast<int64_t>(c10::elementSize(dtype)));
    std::vector<Piece> pieces;
    int64_t filled = 0;
    const auto flush = [&] {
      if (pieces.empty()) return;
      if (pieces.size() == 1) {
        // One slice of one tensor is already contiguous: reduce it in place, no packing.
        at::Tensor view = flats[pieces[0].index].narrow(0, pieces[0].offset, pieces[0].length);
        fn(view);
      } else {
        at::Tensor bucket = at::empty({filled}, flats[pieces[0].index].options());
        int64_t pos = 0;
        for (const auto& p : pieces) {
          bucket.narrow(0, pos, p.length).copy_(flats[p.index].narrow(0, p.offset, p.length));
          pos += p.length;
        }
        fn(bucket);
        pos = 0;
        for (const auto& p : pieces) {
          flats[p.index].narrow(0, p.offset, p.length).copy_(bucket.narrow(0, pos, p.length));
          pos += p.length;
        }
      }
      pieces.clear();
      filled = 0;
    };
    for (const size_t i : indices) {
      const int64_t n = flats[i].numel();
      for (int64_t offset = 0; offset < n;) {
        const int64_t length = std::min(n - offset, capacity - filled);
        pieces.push_back({i, offset, length});
        filled += length;
        offset += length;
        if (filled == capacity) flush();
      }
    }
    flush();
  }

  for (size_t i = 0; i < tensors.size(); ++i) {
    if (!flats[i].is_alias_of(tensors[i])) tensors[i].copy_(flats[i].view(tensors[i].sizes()));
  }
}

void Communicator::broadcast(std::vector<at::Tensor>& tensors, int64_t root, int64_t bucket_bytes) {
  check_defined(tensors, "broadcast");
  TORCH_CHECK(root >= 0 && root < world_size_, "broadcast: root ", root, " is not in [0, ", world_size_, ")");
  TORCH_CHECK(bucket_bytes > 0, "broadcast: bucket_bytes must be > 0, got ", bucket_bytes);
  if (!backend_) return;
  for_each_bucket(tensors, bucket_bytes, "broadcast",
                  [&](at::Tensor& bucket) { run("broadcast", [&] { backend_->broadcast(bucket, root); }); });
  if (rank_ == root) bytes_ += total_bytes(tensors);
}

void Communicator::all_reduce_mean(std::vector<at::Tensor>& tensors, int64_t bucket_bytes) {
  check_defined(tensors, "all_reduce_mean");
  for (const auto& t : tensors) {
    TORCH_CHECK(at::isFloatingType(t.scalar_type()), "all_reduce_mean: needs floating-point tensors, got ",
                t.scalar_type());
  }
  TORCH_CHECK(bucket_bytes > 0, "all_reduce_mean: bucket_bytes must be > 0, got ", bucket_bytes);
  if (!backend_) return;
  for_each_bucket(tensors, bucket_bytes, "all_reduce_mean", [&](at::Tensor& bucket) {
    run("all_reduce_mean", [&] { backend_->all_reduce_sum(bucket); });
    bucket.div_(static_cast<double>(world_size_));
  });
  bytes_ += total_bytes(tensors);
}

void Communicator::all_reduce_sum(at::Tensor& tensor) {
  TORCH_CHECK(tensor.defined(), "all_reduce_sum: the tensor is undefined");
  if (!backend_) return;
  std::vector<at::Tensor> one{tensor};
  // One bucket holding the whole tensor.
  const int64_t bytes = std::max<int64_t>(1, static_cast<int64_t>(tensor.nbytes()));
  for_each_bucket(one, bytes, "all_reduce_sum",
                  [&](at::Tensor& bucket) { run("all_reduce_sum", [&] { backend_->all_reduce_sum(bucket); }); });
  bytes_ += static_cast<int64_t>(tensor.nbytes());
}

at::Tensor Communicator::reduce_scatter_mean(const at::Tensor& flat, int64_t bucket_bytes) {
  TORCH_CHECK(flat.defined() && flat.dim() == 1, "reduce_scatter_mean: needs a 1-D tensor, got ",
              flat.defined() ? flat.sizes() : at::IntArrayRef{});
  TORCH_CHECK(flat.numel() % world_size_ == 0, "reduce_scatter_mean: numel ", flat.numel(),
              " is not divisible by the world size ", world_size_);
  TORCH_CHECK(at::isFloatingType(flat.scalar_type()), "reduce_scatter_mean: needs a floating-point tensor, got ",
              flat.scalar_type());
  if (!backend_) return flat.clone();
  at::Tensor input = flat.to(backend_->device()).contiguous();
  at::Tensor shard;
  TORCH_CHECK(bucket_bytes > 0, "reduce_scatter_mean: bucket_bytes must be > 0, got ", bucket_bytes);
  run("reduce_scatter_mean", [&] { shard = backend_->reduce_scatter_sum(input, bucket_bytes); });
  shard.div_(static_cast<double>(world_size_));
  bytes_ += static_cast<int64_t>(flat.nbytes()) / world_size_ * (world_size_ - 1);
  return shard.to(flat.device());
}

at::Tensor Communicator::all_gather(const at::Tensor& shard) {
  TORCH_CHECK(shard.defined() && shard.dim() >= 1, "all_gather: needs a tensor with at least one dim");
  if (!backend_) return shard.clone();
  at::Tensor input = shard.to(backend_->device()).contiguous();
  std::vector<int64_t> sizes = shard.sizes().vec();
  const int64_t rows = sizes[0];
  sizes[0] *= world_size_;
  at::Tensor gathered = at::empty(sizes, input.options());
  std::vector<at::Tensor> outputs;
  for (int64_t r = 0; r < world_size_; ++r) outputs.push_back(gathered.narrow(0, r * rows, rows));
  run("all_gather", [&] { backend_->all_gather(input, outputs); });
  bytes_ += static_cast<int64_t>(shard.nbytes());
  return gathered.to(shard.device());
}

void Communicator::barrier() {
  if (!backend_) return;
  run("barrier", [&] { backend_->barrier(); });
}

}  // namespace trig::train
