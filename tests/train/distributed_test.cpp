// Distributed layer: environment parsing, the single-process identities, and real 2-rank runs over
// loopback. The 2-rank tests start this binary twice more (posix_spawn of /proc/self/exe, no fork of a
// threaded process) running only DistWorker.Run, which does nothing unless TRIG_DIST_WORKER=1.

#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>
#include <ATen/Parallel.h>
#include <arpa/inet.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "tests/support/process.h"
#include "tests/support/shared_data.h"
#include "trig/core/error.h"
#include "trig/core/runtime.h"
#include "trig/train/distributed.h"

extern char** environ;

namespace trig::train {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// The variable a trig::Error names, or "" when `fn` does not throw one.
template <class Fn>
std::string error_field(Fn&& fn) {
  try {
    fn();
  } catch (const Error& e) {
    return e.field();
  }
  return "";
}

// ---------------------------------------------------------------------------------------------------
// DistributedEnv

TEST(DistributedEnv, DefaultsToOneProcess) {
  const auto env = DistributedEnv::from_variables({});
  EXPECT_EQ(env.rank, 0);
  EXPECT_EQ(env.world_size, 1);
  EXPECT_EQ(env.local_rank, 0);
  EXPECT_EQ(env.master_addr, "127.0.0.1");
  EXPECT_EQ(env.master_port, 29500);
  EXPECT_FALSE(env.distributed());
}

TEST(DistributedEnv, TorchrunVariables) {
  const auto env = DistributedEnv::from_variables({{"RANK", "5"},
                                                   {"WORLD_SIZE", "8"},
                                                   {"LOCAL_RANK", "1"},
                                                   {"MASTER_ADDR", "node-17"},
                                                   {"MASTER_PORT", "1234"},
                                                   // torchrun inside an srun step: torchrun's values win
                                                   {"SLURM_PROCID", "0"},
                                                   {"SLURM_NTASKS", "2"},
                                                   {"SLURM_LOCALID", "0"}});
  EXPECT_EQ(env.rank, 5);
  EXPECT_EQ(env.world_size, 8);
  EXPECT_EQ(env.local_rank, 1);
  EXPECT_EQ(env.master_addr, "node-17");
  EXPECT_EQ(env.master_port, 1234);
  EXPECT_TRUE(env.distributed());
}

TEST(DistributedEnv, SlurmFallback) {
  const auto env = DistributedEnv::from_variables(
      {{"SLURM_PROCID", "3"}, {"SLURM_NTASKS", "4"}, {"SLURM_LOCALID", "3"}, {"MASTER_ADDR", "10.0.0.2"}});
  EXPECT_EQ(env.rank, 3);
  EXPECT_EQ(env.world_size, 4);
  EXPECT_EQ(env.local_rank, 3);
  EXPECT_EQ(env.master_addr, "10.0.0.2");
  EXPECT_EQ(env.master_port, 29500);
}

TEST(DistributedEnv, MalformedValuesNameTheVariable) {
  const auto field = [](std::map<std::string, std::string> vars) {
    return error_field([&] { DistributedEnv::from_variables(vars); });
  };
  EXPECT_EQ(field({{"RANK", "one"}, {"WORLD_SIZE", "2"}}), "RANK");
  EXPECT_EQ(field({{"RANK", "1"}, {"WORLD_SIZE", "2x"}}), "WORLD_SIZE");
  EXPECT_EQ(field({{"RANK", "0"}, {"WORLD_SIZE", "0"}}), "WORLD_SIZE");
  EXPECT_EQ(field({{"RANK", "-1"}, {"WORLD_SIZE", "2"}}), "RANK");
  EXPECT_EQ(field({{"RANK", "2"}, {"WORLD_SIZE", "2"}}), "RANK");          // rank out of range
  EXPECT_EQ(field({{"RANK", ""}, {"WORLD_SIZE", "2"}}), "RANK");           // set but empty
  EXPECT_EQ(field({{"RANK", "1"}}), "WORLD_SIZE");                         // lone rank
  EXPECT_EQ(field({{"WORLD_SIZE", "2"}}), "RANK");                         // lone world size
  EXPECT_EQ(field({{"LOCAL_RANK", "x"}}), "LOCAL_RANK");
  EXPECT_EQ(field({{"MASTER_PORT", "70000"}}), "MASTER_PORT");
  EXPECT_EQ(field({{"MASTER_PORT", "29500 "}}), "MASTER_PORT");
  EXPECT_EQ(field({{"MASTER_ADDR", ""}}), "MASTER_ADDR");
  EXPECT_EQ(field({{"SLURM_PROCID", "a"}, {"SLURM_NTASKS", "2"}}), "SLURM_PROCID");
  EXPECT_EQ(field({{"SLURM_PROCID", "0"}, {"SLURM_NTASKS", "2"}, {"SLURM_LOCALID", "-3"}}), "SLURM_LOCALID");
  // The message itself names the variable too (tools print only what()).
  try {
    DistributedEnv::from_variables({{"RANK", "one"}, {"WORLD_SIZE", "2"}});
    FAIL() << "malformed RANK accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("RANK"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("one"), std::string::npos) << e.what();
  }
}

// Sets and restores process environment variables for one test.
class ScopedEnv {
 public:
  explicit ScopedEnv(const std::map<std::string, std::string>& vars) {
    for (const char* name : {"RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT", "SLURM_PROCID",
                             "SLURM_NTASKS", "SLURM_LOCALID"}) {
      if (const char* old = std::getenv(name)) saved_[name] = old;
      else saved_[name] = std::nullopt;
      unsetenv(name);
    }
    for (const auto& [k, v] : vars) setenv(k.c_str(), v.c_str(), 1);
  }
  ~ScopedEnv() {
    for (const auto& [k, v] : saved_) {
      if (v) setenv(k.c_str(), v->c_str(), 1);
      else unsetenv(k.c_str());
    }
  }

 private:
  std::map<std::string, std::optional<std::string>> saved_;
};

TEST(DistributedEnv, ReadsTheProcessEnvironment) {
  {
    ScopedEnv scoped({});
    EXPECT_EQ(DistributedEnv::from_environment().world_size, 1);
  }
  {
    ScopedEnv scoped({{"RANK", "1"}, {"WORLD_SIZE", "3"}, {"MASTER_PORT", "4321"}});
    const auto env = DistributedEnv::from_environment();
    EXPECT_EQ(env.rank, 1);
    EXPECT_EQ(env.world_size, 3);
    EXPECT_EQ(env.master_port, 4321);
  }
  {
    ScopedEnv scoped({{"SLURM_PROCID", "1"}, {"SLURM_NTASKS", "zwei"}});
    EXPECT_EQ(error_field([] { DistributedEnv::from_environment(); }), "SLURM_NTASKS");
  }
}

// ---------------------------------------------------------------------------------------------------
// One process

TEST(Communicator, SingleProcessCollectivesAreIdentities) {
  auto comm = Communicator::create(DistributedEnv{}, c10::Device(c10::kCPU), milliseconds(1000));
  EXPECT_EQ(comm->rank(), 0);
  EXPECT_EQ(comm->world_size(), 1);
  EXPECT_EQ(comm->backend_name(), "none");

  const at::Tensor a0 = at::randn({3, 4});
  const at::Tensor b0 = at::arange(5, at::kLong);
  std::vector<at::Tensor> tensors{a0.clone(), b0.clone()};
  comm->broadcast(tensors);
  EXPECT_TRUE(at::equal(tensors[0], a0));
  EXPECT_TRUE(at::equal(tensors[1], b0));

  std::vector<at::Tensor> grads{a0.clone(), a0.t().clone().t()};
  comm->all_reduce_mean(grads, 8);
  EXPECT_TRUE(at::equal(grads[0], a0));
  EXPECT_TRUE(at::equal(grads[1], a0));

  at::Tensor counter = at::full({1}, 7, at::kLong);
  comm->all_reduce_sum(counter);
  EXPECT_EQ(counter.item<int64_t>(), 7);

  const at::Tensor flat = at::randn({6});
  const at::Tensor shard = comm->reduce_scatter_mean(flat);
  EXPECT_TRUE(at::equal(shard, flat));
  EXPECT_FALSE(shard.is_alias_of(flat));  // a new tensor, as with several ranks
  const at::Tensor gathered = comm->all_gather(flat);
  EXPECT_TRUE(at::equal(gathered, flat));
  EXPECT_FALSE(gathered.is_alias_of(flat));
  comm->barrier();
  EXPECT_EQ(comm->bytes_communicated(), 0);

  // Misuse is caught in a single process too, not first on a cluster.
  std::vector<at::Tensor> ints{at::ones({2}, at::kInt)};
  EXPECT_THROW(comm->all_reduce_mean(ints), c10::Error);
  EXPECT_THROW(comm->reduce_scatter_mean(at::ones({2, 2})), c10::Error);
  EXPECT_THROW(comm->broadcast(tensors, 1), c10::Error);
  std::vector<at::Tensor> undefined{at::Tensor()};
  EXPECT_THROW(comm->all_reduce_mean(undefined), c10::Error);
  EXPECT_THROW(comm->all_reduce_mean(grads, 0), c10::Error);
}

TEST(Communicator, RejectsBadArguments) {
  DistributedEnv env;
  env.rank = 2;
  env.world_size = 2;
  EXPECT_EQ(error_field([&] { Communicator::create(env, c10::Device(c10::kCPU), milliseconds(1000)); }), "RANK");
  EXPECT_EQ(error_field([] { Communicator::create(DistributedEnv{}, c10::Device(c10::kCPU), milliseconds(0)); }),
            "timeout");
}

// ---------------------------------------------------------------------------------------------------
// Several processes

// A TCP port that was free a moment ago (bind to port 0 and ask).

// key=value lines a worker wrote when it finished without failures.
std::map<std::string, std::string> read_result(const fs::path& path) {
  std::map<std::string, std::string> out;
  std::ifstream in(path);
  for (std::string line; std::getline(in, line);) {
    const auto eq = line.find('=');
    if (eq != std::string::npos) out[line.substr(0, eq)] = line.substr(eq + 1);
  }
  return out;
}

struct WorkerOutcome {
  int status = -1;                            // waitpid status
  bool timed_out = false;                     // killed by the parent
  std::map<std::string, std::string> result;  // empty when the worker failed
  std::string log;
  bool exited_ok() const { return !timed_out && WIFEXITED(status) && WEXITSTATUS(status) == 0; }
  bool killed_by(int sig) const { return !timed_out && WIFSIGNALED(status) && WTERMSIG(status) == sig; }
};

// Runs `scenario` on ranks 0..world-1 as child processes and waits (at most `limit`) for the ranks in
// `wait_for` (all when empty); any other rank still running after that is killed.
std::vector<WorkerOutcome> run_workers(const std::string& scenario, int world, const fs::path& dir,
                                       std::chrono::seconds limit, std::vector<int> wait_for = {}) {
  const std::string exe = fs::read_symlink("/proc/self/exe").string();
  const int port = test::free_port();
  // Launcher and gtest sharding variables of this process must not leak into the workers.
  const auto base_env = test::environment_without_launcher({"GTEST_", "TRIG_DIST_"});
  std::vector<pid_t> pids;
  std::vector<WorkerOutcome> outcomes(world);
  for (int r = 0; r < world; ++r) {
    std::vector<std::string> env = base_env;
    env.push_back("TRIG_DIST_WORKER=1");
    env.push_back("TRIG_DIST_SCENARIO=" + scenario);
    env.push_back("TRIG_DIST_DIR=" + dir.string());
    env.push_back("RANK=" + std::to_string(r));
    env.push_back("WORLD_SIZE=" + std::to_string(world));
    env.push_back("LOCAL_RANK=" + std::to_string(r));
    env.push_back("MASTER_ADDR=127.0.0.1");
    env.push_back("MASTER_PORT=" + std::to_string(port));
    pids.push_back(test::spawn_process(exe, {"--gtest_filter=DistWorker.Run"}, env, dir / ("rank" + std::to_string(r) + ".log")));
  }

  if (wait_for.empty()) {
    for (int r = 0; r < world; ++r) wait_for.push_back(r);
  }
  const auto deadline = Clock::now() + limit;
  std::vector<bool> done(world, false);
  const auto all_waited = [&] {
    for (int r : wait_for) {
      if (!done[r]) return false;
    }
    return true;
  };
  while (!all_waited() && Clock::now() < deadline) {
    for (int r = 0; r < world; ++r) {
      if (done[r] || pids[r] < 0) {
        done[r] = true;
        continue;
      }
      if (waitpid(pids[r], &outcomes[r].status, WNOHANG) == pids[r]) done[r] = true;
    }
    std::this_thread::sleep_for(milliseconds(10));
  }
  for (int r = 0; r < world; ++r) {
    if (!done[r] && pids[r] >= 0) {
      // Over the limit, or no longer needed (a worker that sleeps on purpose): kill and reap.
      const bool expected = std::find(wait_for.begin(), wait_for.end(), r) == wait_for.end();
      kill(pids[r], SIGKILL);
      waitpid(pids[r], &outcomes[r].status, 0);
      outcomes[r].timed_out = !expected;
    }
    const fs::path prefix = dir / ("rank" + std::to_string(r));
    outcomes[r].log = test::read_text(prefix.string() + ".log");
    outcomes[r].result = read_result(prefix.string() + ".result");
  }
  return outcomes;
}

std::string describe(const std::vector<WorkerOutcome>& outcomes) {
  std::ostringstream os;
  for (size_t r = 0; r < outcomes.size(); ++r) {
    const auto& o = outcomes[r];
    os << "--- rank " << r << (o.timed_out ? " (killed at the time limit)" : "") << ", status " << o.status;
    if (WIFSIGNALED(o.status)) os << " (signal " << WTERMSIG(o.status) << ")";
    os << " ---\n" << o.log << "\n";
  }
  return os.str();
}

TEST(CommunicatorTwoRanks, CollectivesMatchHandComputedValues) {
  test::ScratchDir dir;
  const auto start = Clock::now();
  const auto out = run_workers("collectives", 2, dir.path(), std::chrono::seconds(60));
  for (int r = 0; r < 2; ++r) {
    ASSERT_TRUE(out[r].exited_ok()) << describe(out);
    ASSERT_EQ(out[r].result.count("ok"), 1u) << "rank " << r << " did not finish\n" << describe(out);
  }
  // Both ranks agree on the bytes of the big all-reduce: world-independent 4 bytes per float.
  EXPECT_EQ(out[0].result.at("big_bytes"), out[1].result.at("big_bytes"));
  std::cout << "[ info ] all_reduce_mean of " << out[0].result.at("big_numel") << " floats, 2 ranks: "
            << out[0].result.at("big_bytes") << " bytes counted per rank, " << out[0].result.at("big_ms")
            << " ms; 2-rank run " << seconds_since(start) << " s\n";
}

// A rank that is killed (SIGKILL, no clean-up) right after a barrier: the survivor's next collective
// fails with an error naming the operation and its rank, well within the timeout.
void expect_survivor_fails(int victim) {
  test::ScratchDir dir;
  const std::string scenario = "peer_killed_" + std::to_string(victim);
  const int survivor = 1 - victim;
  const auto out = run_workers(scenario, 2, dir.path(), std::chrono::seconds(30));
  EXPECT_TRUE(out[victim].killed_by(SIGKILL)) << describe(out);
  ASSERT_TRUE(out[survivor].exited_ok()) << describe(out);
  const auto& result = out[survivor].result;
  ASSERT_EQ(result.count("ok"), 1u) << describe(out);
  const std::string message = result.at("message");
  EXPECT_NE(message.find("all_reduce_mean"), std::string::npos) << message;
  EXPECT_NE(message.find("rank " + std::to_string(survivor) + " of 2"), std::string::npos) << message;
  const double seconds = std::stod(result.at("seconds"));
  std::cout << "[ info ] rank " << survivor << " failed after " << seconds << " s: " << message << "\n";
  EXPECT_LT(seconds, 5.0 + 1.0) << message;  // timeout 5 s (+ slack)
}

TEST(CommunicatorTwoRanks, KilledPeerFailsTheSurvivorNotHangs) { expect_survivor_fails(1); }

TEST(CommunicatorTwoRanks, KilledStoreServerFailsTheSurvivorNotHangs) { expect_survivor_fails(0); }

// A killed rank with the default 300 s timeout: the survivors notice by liveness (their waits check
// the peers' heartbeats), not by the timeout, and the error names the dead rank. (Gloo, on 1.13, sees
// the closed connection at once.)
// The same for a rank that throws (its communicator is destroyed while the exception unwinds: not a
// clean exit, so it stops beating without marking itself done).
void expect_dead_peer_noticed(const std::string& scenario) {
  test::ScratchDir dir;
  const auto out = run_workers(scenario, 3, dir.path(), std::chrono::seconds(60));
  if (scenario == "liveness") {
    EXPECT_TRUE(out[2].killed_by(SIGKILL)) << describe(out);
  } else {
    EXPECT_FALSE(out[2].exited_ok()) << describe(out);
  }
  for (int r : {0, 1}) {
    ASSERT_TRUE(out[r].exited_ok()) << describe(out);
    ASSERT_EQ(out[r].result.count("ok"), 1u) << describe(out);
    const std::string message = out[r].result.at("message");
    const double seconds = std::stod(out[r].result.at("seconds"));
    std::cout << "[ info ] rank " << r << " failed after " << seconds << " s: " << message << "\n";
    EXPECT_LT(seconds, 10.0) << message;  // liveness 5 s; the timeout is 300 s
    // Rank 0 serves the store, so it sees the heartbeat stop; rank 1 may instead see rank 0's server
    // close once rank 0 has failed and exited, which is as fast.
    if (r == 0 && message.find("(store") != std::string::npos) {
      EXPECT_NE(message.find("rank 2 has died"), std::string::npos) << message;
    }
  }
}

TEST(CommunicatorRanks, KilledPeerIsNoticedWithinSecondsNotAtTheTimeout) { expect_dead_peer_noticed("liveness"); }

TEST(CommunicatorRanks, PeerThatThrowsIsNoticedWithinSeconds) { expect_dead_peer_noticed("throws"); }

// 3 and 4 ranks: all-reduce of lengths that do not split evenly, a bucketed reduce-scatter (many
// rounds) and all-gather. Every rank checks its result against the sum in rank order it computes
// itself from every rank's seeded data: bit-identical on the store backend (each element is summed
// once, by its owner, in rank order) and across ranks on any backend.
TEST(CommunicatorRanks, ThreeAndFourRanksAgreeBitForBit) {
  for (int world : {3, 4}) {
    test::ScratchDir dir;
    const auto out = run_workers("ring", world, dir.path(), std::chrono::seconds(90));
    for (int r = 0; r < world; ++r) {
      ASSERT_TRUE(out[r].exited_ok()) << "world " << world << "\n" << describe(out);
      ASSERT_EQ(out[r].result.count("ok"), 1u) << "world " << world << ", rank " << r << "\n" << describe(out);
      EXPECT_EQ(out[r].result.at("all_reduce_hash"), out[0].result.at("all_reduce_hash")) << "world " << world << ", rank " << r;
    }
  }
}

TEST(CommunicatorRanks, HundredCollectivesLeaveNoKeysBehind) {
  test::ScratchDir dir;
  const auto out = run_workers("cleanup", 3, dir.path(), std::chrono::seconds(120));
  for (int r = 0; r < 3; ++r) {
    ASSERT_TRUE(out[r].exited_ok()) << describe(out);
    ASSERT_EQ(out[r].result.count("ok"), 1u) << describe(out);
  }
  const auto keys_10 = std::stoll(out[0].result.at("keys_after_10")), keys_100 = std::stoll(out[0].result.at("keys_after_100"));
  std::cout << "[ info ] store keys after 10 collectives " << keys_10 << ", after 100 " << keys_100 << "\n";
  // Peers may already be inside the next collective (a few keys of their own) or have marked
  // themselves done when rank 0 counts; a leak would leave at least 4 barrier keys per collective.
  EXPECT_GT(keys_10, 0);
  EXPECT_LE(keys_100, keys_10 + 10) << "finished collectives left keys in the store";
  EXPECT_LT(keys_100, 50) << "100 collectives left keys in the store";
}

TEST(CommunicatorRanks, ZeroOneReduceScatterKeepsTheStoreToAboutOneBucket) {
  test::ScratchDir dir;
  const auto out = run_workers("zero_memory", 2, dir.path(), std::chrono::seconds(120));
  for (int r = 0; r < 2; ++r) {
    ASSERT_TRUE(out[r].exited_ok()) << describe(out);
    ASSERT_EQ(out[r].result.count("ok"), 1u) << describe(out);
  }
  const double server = std::stod(out[0].result.at("grown_mb")) - std::stod(out[1].result.at("grown_mb"));
  std::cout << "[ info ] 96 MiB reduce-scatter in 2 MiB rounds: rank 0 grew " << out[0].result.at("grown_mb")
            << " MB, rank 1 " << out[1].result.at("grown_mb") << " MB\n";
  EXPECT_LT(server, 48.0) << "the store held more than a few buckets (the whole flat tensor is 96 MiB)";
}

// A rank that stays alive but never joins the collective: rank 0 gives up after its timeout.
TEST(CommunicatorTwoRanks, SilentPeerTimesOut) {
  test::ScratchDir dir;
  const auto out = run_workers("silent_peer", 2, dir.path(), std::chrono::seconds(30), {0});
  ASSERT_TRUE(out[0].exited_ok()) << describe(out);
  ASSERT_EQ(out[0].result.count("ok"), 1u) << describe(out);
  const std::string message = out[0].result.at("message");
  EXPECT_NE(message.find("all_reduce_sum"), std::string::npos) << message;
  EXPECT_NE(message.find("rank 0 of 2"), std::string::npos) << message;
  const double seconds = std::stod(out[0].result.at("seconds"));
  EXPECT_GT(seconds, 1.0) << message;  // it did wait ...
  EXPECT_LT(seconds, 1.5 + 2.0) << message;  // ... but not much past the 1.5 s timeout
}

// A CUDA job on a build without ProcessGroupNCCL is refused before any rendezvous, naming the cause,
// instead of staging every gradient through the CPU (LibTorch 1.13 CPU builds test this in CI).
TEST(Communicator, CudaWithoutNcclIsAnErrorNotAFallback) {
  if (!nccl_versions().header.empty()) GTEST_SKIP() << "this build has ProcessGroupNCCL (nccl.h " << nccl_versions().header << ")";
  DistributedEnv env;
  env.rank = 0;
  env.world_size = 2;
  env.master_port = test::free_port();
  const auto start = Clock::now();
  try {
    Communicator::create(env, c10::Device(c10::kCUDA, 0), milliseconds(60000));
    ADD_FAILURE() << "a CUDA communicator was created without NCCL";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no ProcessGroupNCCL"), std::string::npos) << e.what();
  }
  EXPECT_LT(seconds_since(start), 1.0) << "refused before the rendezvous, not after its timeout";
}

// A missing peer at start-up: create() fails after the timeout instead of waiting forever.
TEST(CommunicatorTwoRanks, MissingPeerFailsTheRendezvous) {
  for (int rank : {0, 1}) {
    DistributedEnv env;
    env.rank = rank;
    env.world_size = 2;
    env.master_port = test::free_port();
    const auto start = Clock::now();
    try {
      Communicator::create(env, c10::Device(c10::kCPU), milliseconds(1000));
      ADD_FAILURE() << "rank " << rank << " created a 2-rank communicator alone";
    } catch (const Error& e) {
      EXPECT_EQ(e.field(), "rendezvous");
      EXPECT_NE(std::string(e.what()).find("rank " + std::to_string(rank) + " of 2"), std::string::npos) << e.what();
    }
    // c10d's own backoff once took 4.7 s in CI; the listener probe keeps it to the timeout.
    EXPECT_LT(seconds_since(start), 1.0 + 1.5) << "rank " << rank;
  }
}

// A master address that does not resolve fails the rendezvous at the timeout, naming the address.
TEST(CommunicatorTwoRanks, UnresolvableMasterIsNamed) {
  DistributedEnv env;
  env.rank = 1;
  env.world_size = 2;
  env.master_addr = "no-such-host.invalid";  // RFC 6761: never resolves
  env.master_port = test::free_port();
  const auto start = Clock::now();
  try {
    Communicator::create(env, c10::Device(c10::kCPU), milliseconds(1000));
    ADD_FAILURE() << "a communicator was created with an unresolvable master";
  } catch (const Error& e) {
    EXPECT_EQ(e.field(), "rendezvous");
    EXPECT_NE(std::string(e.what()).find("cannot resolve no-such-host.invalid"), std::string::npos) << e.what();
  }
  EXPECT_LT(seconds_since(start), 1.0 + 1.5);
}

// ---------------------------------------------------------------------------------------------------
// The worker side of the 2-rank tests

// f(i) for i = 0..n-1 scaled per rank: with ranks scaling by 1 and 2 the mean is 1.5 f(i), exact in
// binary floating point for these small integers.
at::Tensor pattern(at::IntArrayRef sizes, at::ScalarType dtype, int64_t offset, int64_t rank) {
  int64_t numel = 1;
  for (int64_t s : sizes) numel *= s;
  return (at::arange(numel, at::TensorOptions().dtype(dtype)) + offset).mul_(rank + 1).view(sizes);
}

void write_result(const std::map<std::string, std::string>& values) {
  const fs::path dir = std::getenv("TRIG_DIST_DIR");
  const char* rank = std::getenv("RANK");
  std::ofstream out(dir / (std::string("rank") + rank + ".result"));
  for (const auto& [k, v] : values) out << k << "=" << v << "\n";
  out << "ok=1\n";
}

void collectives_scenario(Communicator& comm) {
  const int64_t r = comm.rank();
  ASSERT_EQ(comm.world_size(), 2);
  // ProcessGroupGloo where LibTorch's gloo headers exist (1.13), the store backend otherwise (2.x wheels).
  EXPECT_TRUE(comm.backend_name() == "gloo" || comm.backend_name() == "store") << comm.backend_name();
  int64_t expected_bytes = 0;

  // broadcast from rank 1: mixed dtypes, a non-contiguous tensor, 16-byte buckets.
  std::vector<at::Tensor> bcast{pattern({3, 4}, at::kFloat, 0, r), pattern({5}, at::kLong, 7, r),
                                pattern({3, 2}, at::kDouble, 1, r).t()};
  std::vector<at::Tensor> bcast_expected{pattern({3, 4}, at::kFloat, 0, 1), pattern({5}, at::kLong, 7, 1),
                                         pattern({3, 2}, at::kDouble, 1, 1).t()};
  comm.broadcast(bcast, 1, 16);
  for (size_t i = 0; i < bcast.size(); ++i) EXPECT_TRUE(at::equal(bcast[i], bcast_expected[i])) << "broadcast " << i;
  if (r == 1) expected_bytes += (12 * 4) + (5 * 8) + (6 * 8);
  EXPECT_EQ(comm.bytes_communicated(), expected_bytes);

  // all_reduce_mean: sizes 7, 15, 1, 0, 12 (non-contiguous) floats and 4 doubles, 24-byte buckets =
  // 6 floats, so tensors are split across buckets and buckets span tensors.
  std::vector<at::Tensor> grads{pattern({7}, at::kFloat, 0, r),    pattern({3, 5}, at::kFloat, 10, r),
                                pattern({4}, at::kDouble, 3, r),   pattern({1}, at::kFloat, 40, r),
                                pattern({0}, at::kFloat, 0, r),    pattern({4, 3}, at::kFloat, 50, r).t()};
  std::vector<at::Tensor> means;
  for (const auto& g : grads) means.push_back(g / static_cast<double>(r + 1) * 1.5);
  EXPECT_FALSE(grads[5].is_contiguous());
  const at::Tensor alias = grads[0];
  comm.all_reduce_mean(grads, 24);
  for (size_t i = 0; i < grads.size(); ++i) {
    EXPECT_TRUE(at::equal(grads[i], means[i])) << "all_reduce_mean tensor " << i << ": " << grads[i];
  }
  EXPECT_TRUE(alias.is_same(grads[0]));  // in place
  expected_bytes += (7 + 15 + 1 + 0 + 12) * 4 + 4 * 8;
  EXPECT_EQ(comm.bytes_communicated(), expected_bytes);

  // all_reduce_sum on an int64 counter.
  at::Tensor counter = at::full({2}, r + 1, at::kLong);
  comm.all_reduce_sum(counter);
  EXPECT_TRUE(at::equal(counter, at::full({2}, 3, at::kLong))) << counter;
  expected_bytes += 2 * 8;

  // reduce_scatter_mean of 10 floats: rank r owns elements [5r, 5r + 5).
  const at::Tensor flat = pattern({10}, at::kFloat, 0, r);
  const at::Tensor shard = comm.reduce_scatter_mean(flat);
  const at::Tensor shard_expected = (at::arange(5, at::kFloat) + 5 * r) * 1.5;
  EXPECT_TRUE(at::equal(shard, shard_expected)) << shard;
  expected_bytes += 10 * 4 / 2;

  // all_gather of 1-D and 2-D shards, in rank order.
  const at::Tensor gathered = comm.all_gather(at::arange(3, at::kFloat) + r);
  EXPECT_TRUE(at::equal(gathered, at::tensor({0.f, 1.f, 2.f, 1.f, 2.f, 3.f}))) << gathered;
  const at::Tensor rows = comm.all_gather(at::full({1, 2}, r, at::kLong));
  EXPECT_TRUE(at::equal(rows, at::tensor({0, 0, 1, 1}, at::kLong).view({2, 2}))) << rows;
  expected_bytes += 3 * 4 + 2 * 8;

  comm.barrier();
  EXPECT_EQ(comm.bytes_communicated(), expected_bytes);

  // The benchmark number: one all_reduce_mean of N floats with the default 25 MiB buckets.
  const int64_t n = int64_t{1} << 22;
  std::vector<at::Tensor> big{at::full({n}, static_cast<float>(r), at::kFloat)};
  const int64_t before = comm.bytes_communicated();
  const auto start = Clock::now();
  comm.all_reduce_mean(big);
  const double ms = seconds_since(start) * 1e3;
  EXPECT_TRUE(at::equal(big[0], at::full({n}, 0.5f)));
  const int64_t big_bytes = comm.bytes_communicated() - before;
  EXPECT_EQ(big_bytes, 4 * n);
  if (!::testing::Test::HasFailure()) {
    write_result({{"big_numel", std::to_string(n)}, {"big_bytes", std::to_string(big_bytes)},
                  {"big_ms", std::to_string(ms)}});
  }
}

// Runs `collective` and records how it failed and how long that took.
template <class Fn>
void expect_failure(Fn&& collective) {
  const auto start = Clock::now();
  try {
    collective();
    ADD_FAILURE() << "the collective succeeded without its peer";
    return;
  } catch (const Error& e) {
    const double seconds = seconds_since(start);
    std::string message = e.what();
    for (char& c : message) {
      if (c == '\n') c = ' ';
    }
    std::cout << "failed after " << seconds << " s: " << message << std::endl;
    write_result({{"message", message}, {"seconds", std::to_string(seconds)}});
  }
}

// Rank r's data for the ring scenario: seeded normals, so the sums round (the order matters).
at::Tensor ring_data(int64_t n, int64_t rank, int64_t salt) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(static_cast<uint64_t>(1000 * salt + rank));
  return at::randn({n}, gen, at::TensorOptions().dtype(at::kFloat));
}

// FNV-1a over the bytes: equal hashes = bit-identical results across ranks.
std::string hash_of(const at::Tensor& t) {
  const at::Tensor c = t.contiguous();
  const auto* p = static_cast<const uint8_t*>(c.data_ptr());
  uint64_t h = 1469598103934665603ull;
  for (size_t i = 0; i < c.nbytes(); ++i) h = (h ^ p[i]) * 1099511628211ull;
  return std::to_string(h);
}

// 100 collectives of every kind in a row: the store's key count after them equals the count after
// the first 10 (each collective deletes its keys), and every result is right.
void cleanup_scenario(Communicator& comm) {
  const int64_t r = comm.rank(), world = comm.world_size();
  int64_t keys_after_10 = -1;
  for (int i = 0; i < 100; ++i) {
    switch (i % 5) {
      case 0: {
        std::vector<at::Tensor> t{at::full({1 << 20}, static_cast<float>(r + i), at::kFloat)};  // 4 MiB: two pieces with the headers
        comm.all_reduce_mean(t);
        const float want = static_cast<float>((world - 1) / 2.0 + i);
        EXPECT_TRUE(at::equal(t[0], at::full({1 << 20}, want, at::kFloat))) << "collective " << i;
        break;
      }
      case 1: {
        std::vector<at::Tensor> t{at::full({7}, static_cast<double>(r), at::kDouble)};
        comm.broadcast(t, i % world);
        EXPECT_TRUE(at::equal(t[0], at::full({7}, static_cast<double>(i % world), at::kDouble))) << i;
        break;
      }
      case 2: {
        const auto shard = comm.reduce_scatter_mean(at::ones({world * 1000}), 256);
        EXPECT_TRUE(at::equal(shard, at::ones({1000}))) << i;
        break;
      }
      case 3: {
        const auto g = comm.all_gather(at::full({3}, r, at::kLong));
        EXPECT_EQ(g.sum().item<int64_t>(), 3 * world * (world - 1) / 2) << i;
        break;
      }
      default:
        comm.barrier();
    }
    if (i == 9) keys_after_10 = comm.store_keys();
  }
  comm.barrier();
  const int64_t keys_after_100 = comm.store_keys();
  if (!::testing::Test::HasFailure()) {
    write_result({{"keys_after_10", std::to_string(keys_after_10)}, {"keys_after_100", std::to_string(keys_after_100)}});
  }
}

// ZeRO-1's reduce-scatter of a 96 MiB flat gradient in 2 MiB rounds: rank 0, which serves the store,
// may grow by little more than the other rank (the old backend posted the whole flat tensor W times:
// +192 MiB on rank 0).
void zero_memory_scenario(Communicator& comm) {
  const int64_t n = int64_t{24} << 20;  // 96 MiB of float32
  at::Tensor flat = at::full({n}, static_cast<float>(comm.rank() + 1), at::kFloat);
  const double before = resident_peak_mb();
  const auto shard = comm.reduce_scatter_mean(flat, 2 << 20);
  EXPECT_TRUE(at::equal(shard, at::full({n / 2}, 1.5f)));
  comm.barrier();
  const double grown = resident_peak_mb() - before;
  if (!::testing::Test::HasFailure()) write_result({{"grown_mb", std::to_string(grown)}});
}

void ring_scenario(Communicator& comm) {
  const int64_t r = comm.rank(), world = comm.world_size();
  const bool exact = comm.backend_name() == "store";  // Gloo's own reduction order is its own
  std::string hashes;
  for (const int64_t n : {int64_t{1}, world + 1, int64_t{1000003}}) {
    std::vector<at::Tensor> x{ring_data(n, r, n)};
    at::Tensor expected = ring_data(n, 0, n);
    for (int64_t src = 1; src < world; ++src) expected = expected + ring_data(n, src, n);
    comm.all_reduce_sum(x[0]);
    if (exact) {
      EXPECT_TRUE(at::equal(x[0], expected)) << "all_reduce_sum of " << n << ", rank " << r;
    } else {
      EXPECT_TRUE(at::allclose(x[0], expected, 1e-5, 1e-5)) << n;
    }
    hashes += hash_of(x[0]) + ",";
  }
  // ZeRO-1's reduce-scatter in 1 KiB rounds: 24000 floats per rank's chunk = many rounds.
  const int64_t chunk = 24000;
  const at::Tensor flat = ring_data(chunk * world, r, 7);
  at::Tensor expected = ring_data(chunk * world, 0, 7);
  for (int64_t src = 1; src < world; ++src) expected = expected + ring_data(chunk * world, src, 7);
  const at::Tensor shard = comm.reduce_scatter_mean(flat, 1024);
  const at::Tensor want = expected.narrow(0, r * chunk, chunk) / static_cast<double>(world);
  if (exact) {
    EXPECT_TRUE(at::equal(shard, want)) << "reduce_scatter_mean, rank " << r;
  } else {
    EXPECT_TRUE(at::allclose(shard, want, 1e-5, 1e-5));
  }
  const at::Tensor gathered = comm.all_gather(shard);
  hashes += hash_of(gathered);
  // Over the store's 4 MiB pieces: a 6 MiB shard per rank gathered, and a reduce-scatter whose
  // chunks (6 MiB each) span pieces within the default 25 MiB rounds.
  const int64_t big = 3 << 19;  // 1.5 M floats = 6 MiB
  const at::Tensor big_shard = ring_data(big, r, 11);
  const at::Tensor all = comm.all_gather(big_shard);
  for (int64_t src = 0; src < world; ++src) {
    EXPECT_TRUE(at::equal(all.narrow(0, src * big, big), ring_data(big, src, 11))) << "all_gather piece of rank " << src;
  }
  const at::Tensor big_flat = ring_data(big * world, r, 13);
  at::Tensor big_sum = ring_data(big * world, 0, 13);
  for (int64_t src = 1; src < world; ++src) big_sum = big_sum + ring_data(big * world, src, 13);
  const at::Tensor big_mine = comm.reduce_scatter_mean(big_flat);
  const at::Tensor big_want = big_sum.narrow(0, r * big, big) / static_cast<double>(world);
  EXPECT_TRUE(exact ? at::equal(big_mine, big_want) : at::allclose(big_mine, big_want, 1e-5, 1e-5)) << "6 MiB reduce_scatter";
  // Each rank's shard is its own piece: the ranks compare what they gather of them.
  hashes += "," + hash_of(comm.all_gather(big_mine)) + "," + hash_of(all);
  comm.barrier();
  if (!::testing::Test::HasFailure()) write_result({{"all_reduce_hash", hashes}});
}

TEST(DistWorker, Run) {
  if (std::getenv("TRIG_DIST_WORKER") == nullptr) GTEST_SKIP() << "helper process of the CommunicatorTwoRanks tests";
  at::set_num_threads(1);
  const char* scenario_var = std::getenv("TRIG_DIST_SCENARIO");
  ASSERT_NE(scenario_var, nullptr) << "TRIG_DIST_SCENARIO is unset";
  const std::string scenario = scenario_var;
  const auto env = DistributedEnv::from_environment();
  const milliseconds timeout(scenario == "silent_peer" ? 1500 : scenario == "liveness" || scenario == "throws" ? 300000 : 5000);
  auto comm = Communicator::create(env, c10::Device(c10::kCPU), timeout);
  ASSERT_EQ(comm->rank(), env.rank);

  if (scenario == "collectives") {
    // A write to a peer that has gone must fail with EPIPE, not kill the rank with SIGPIPE (which is
    // how a Gloo rank died when its peer threw): the communicator ignores SIGPIPE.
    int fds[2];
    ASSERT_EQ(pipe(fds), 0);
    close(fds[0]);
    const char byte = 0;
    EXPECT_EQ(write(fds[1], &byte, 1), -1);
    EXPECT_EQ(errno, EPIPE);
    close(fds[1]);
    collectives_scenario(*comm);
  } else if (scenario == "ring") {
    ring_scenario(*comm);
  } else if (scenario == "cleanup") {
    cleanup_scenario(*comm);
  } else if (scenario == "zero_memory") {
    zero_memory_scenario(*comm);
  } else if (scenario == "liveness" || scenario == "throws") {
    comm->barrier();
    if (comm->rank() == 2 && scenario == "liveness") raise(SIGKILL);
    if (comm->rank() == 2) {
      const auto unwinds = [&] {
        const auto held = std::move(comm);  // destroyed while the exception propagates
        throw std::runtime_error("a rank that throws");
      };
      unwinds();
    }
    std::vector<at::Tensor> grads{at::ones({1000})};
    expect_failure([&] { comm->all_reduce_mean(grads); });
  } else if (scenario.rfind("peer_killed_", 0) == 0) {
    const int victim = std::stoi(scenario.substr(std::string("peer_killed_").size()));
    comm->barrier();
    if (comm->rank() == victim) raise(SIGKILL);
    std::vector<at::Tensor> grads{at::ones({1000})};
    expect_failure([&] { comm->all_reduce_mean(grads); });
    // Unusable from now on, and says so at once.
    const auto start = Clock::now();
    EXPECT_THROW(comm->barrier(), Error);
    EXPECT_LT(seconds_since(start), 0.5);
  } else if (scenario == "silent_peer") {
    comm->barrier();
    if (comm->rank() == 1) {
      std::this_thread::sleep_for(std::chrono::seconds(60));  // the parent kills it
      return;
    }
    at::Tensor counter = at::ones({1}, at::kLong);
    expect_failure([&] { comm->all_reduce_sum(counter); });
  } else {
    FAIL() << "unknown scenario " << scenario;
  }
}

}  // namespace
}  // namespace trig::train
