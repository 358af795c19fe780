#pragma once
// Multi-process communication for training on PyTorch's c10d: ranks from the launcher's environment, a
// TCPStore rendezvous (rank 0 serves it), and collectives on ProcessGroupGloo (CPU) or ProcessGroupNCCL
// (CUDA, when this LibTorch build has it). c10d stays behind this header so that the trainer's TUs do
// not pay for its includes. Every rank must call the same collectives in the same order.

#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace trig::train {

// Where this process sits in the job. Read from torchrun's RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR,
// MASTER_PORT; RANK / WORLD_SIZE / LOCAL_RANK fall back to SLURM_PROCID / SLURM_NTASKS / SLURM_LOCALID
// (srun) one by one. Nothing set = a single process (rank 0 of 1).
struct DistributedEnv {
  int64_t rank = 0, world_size = 1, local_rank = 0;
  std::string master_addr = "127.0.0.1";
  int64_t master_port = 29500;

  bool distributed() const { return world_size > 1; }

  // Throws trig::Error naming the variable when a value is malformed or out of range, or when only
  // one of rank / world size is given.
  static DistributedEnv from_environment();
  // The same rules on an explicit name -> value map (a missing key = an unset variable).
  static DistributedEnv from_variables(const std::map<std::string, std::string>& vars);
};

// NCCL as compiled and as loaded: header = NCCL_VERSION_CODE of the nccl.h this build was compiled
// against ("" when built without NCCL), runtime = ncclGetVersion() of the libnccl in this process (""
// when none is loaded, e.g. a CPU LibTorch). Both as "2.27.7".
struct NcclVersions {
  std::string header, runtime;
};
NcclVersions nccl_versions();

class Communicator {
 public:
  // world_size 1: no store, no process group; every collective is a local identity (and sends nothing).
  // Otherwise a TCPStore at master_addr:master_port and ProcessGroupGloo (CPU; the store backend where
  // the build has no gloo headers), or ProcessGroupNCCL when `device` is CUDA (tensors on another
  // device are staged through the backend's device). `timeout` bounds each set-up phase (all ranks reaching the store; connecting the process
  // group) and every collective: a missing rank makes create() throw trig::Error("rendezvous"), and a
  // peer that dies or stops calling makes the collective throw trig::Error naming the operation and this
  // rank, instead of hanging. After such a failure the communicator is unusable; later calls throw at
  // once. Not thread-safe: one thread issues the collectives.
  // backend_for_one_rank: connect a store and process group even for world_size 1 (checks of the
  // backend itself, e.g. NCCL on one GPU: trig_bench allreduce).
  // liveness (the store backend): a peer whose heartbeat has stopped for this long is dead, and a
  // collective waiting on it throws naming that rank without waiting for `timeout`.
  // A CUDA device in a build without ProcessGroupNCCL is an error, not a fall-back through the CPU.
  static std::shared_ptr<Communicator> create(const DistributedEnv& env, c10::Device device,
                                              std::chrono::milliseconds timeout, bool backend_for_one_rank = false,
                                              std::chrono::milliseconds liveness = std::chrono::seconds(5));
  ~Communicator();
  Communicator(const Communicator&) = delete;
  Communicator& operator=(const Communicator&) = delete;

  int64_t rank() const { return rank_; }
  int64_t world_size() const { return world_size_; }
  c10::Device device() const { return device_; }
  // "none" (world_size 1), "gloo", "store" (CPU ranks on a LibTorch without gloo headers) or "nccl".
  std::string backend_name() const;

  // In place: every tensor takes root's values. Tensors are packed per dtype into buckets of at most
  // bucket_bytes (a tensor may span buckets); any dtype.
  void broadcast(std::vector<at::Tensor>& tensors, int64_t root = 0, int64_t bucket_bytes = 25 << 20);
  // In place: every tensor becomes the mean over ranks. Packed like broadcast; each bucket is
  // all-reduced (sum) and divided by world_size. Floating-point tensors only.
  void all_reduce_mean(std::vector<at::Tensor>& tensors, int64_t bucket_bytes = 25 << 20);
  // In place sum over ranks of one tensor (metrics, counters; integer dtypes allowed).
  void all_reduce_sum(at::Tensor& tensor);

  // ZeRO-1 building blocks on one flat 1-D tensor whose numel is divisible by world_size.
  // Returns (a new tensor) the mean over ranks of flat.chunk(world_size)[rank()]. The store backend
  // moves it in rounds of about bucket_bytes (its server never holds the whole flat tensor W times).
  at::Tensor reduce_scatter_mean(const at::Tensor& flat, int64_t bucket_bytes = 25 << 20);
  // Returns (a new tensor) every rank's `shard` concatenated along dim 0 in rank order; all ranks pass
  // the same shape and dtype.
  at::Tensor all_gather(const at::Tensor& shard);
  void barrier();

  // Payload bytes this rank put into collectives so far, counted at the API, not on the wire (the wire
  // traffic depends on the backend's algorithm), once per element however many peers receive it:
  //   all_reduce_mean / all_reduce_sum: nbytes of every tensor;  broadcast: nbytes on the root, 0 elsewhere;
  //   reduce_scatter_mean: nbytes * (W-1)/W (the chunks other ranks own);  all_gather: shard nbytes;
  //   barrier: 0.  Always 0 when world_size is 1; a collective that fails adds nothing.
  int64_t bytes_communicated() const { return bytes_.load(); }

  // Keys in the rendezvous store now (TCPStore's count; -1 without a store): finished collectives
  // delete theirs, so this stays bounded however many collectives ran (a check of the clean-up).
  int64_t store_keys() const;

  struct Backend;  // the c10d process group behind this communicator (distributed.cpp)

 private:
  Communicator(int64_t rank, int64_t world_size, c10::Device device, std::chrono::milliseconds timeout);
  // Runs one backend call; turns any failure into trig::Error(op, rank) and marks the communicator failed.
  template <class Fn>
  void run(const char* op, Fn&& fn);
  // Packs `tensors` into buckets and applies `op` to each bucket (1-D, contiguous, on the backend's device).
  template <class Fn>
  void for_each_bucket(std::vector<at::Tensor>& tensors, int64_t bucket_bytes, const char* op, Fn&& fn);

  int64_t rank_ = 0, world_size_ = 1;
  c10::Device device_;
  std::chrono::milliseconds timeout_;
  std::unique_ptr<Backend> backend_;
  bool failed_ = false;
  std::atomic<int64_t> bytes_{0};
};

}  // namespace trig::train
