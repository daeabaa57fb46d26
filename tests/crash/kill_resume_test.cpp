// tests/crash/kill_resume_test.cpp: crash safety of long runs (issue 16). A training run
// (fec_crash_worker: TD3 on Pendulum with its replay buffer, and the diffusion trainer) is
// killed with SIGKILL again and again: each start is allowed one committed checkpoint, then
// killed at a moment drawn from a seeded generator, or, every second start, while its next
// checkpoint is being written (as soon as that write's temporary file appears). After every kill the latest checkpoint must load into fresh objects, with
// a step that never goes back; the run then resumes. Finished, its final checkpoint must be
// byte for byte the uninterrupted run's: networks, optimizer moments, EMA, replay buffer,
// generators and environment all resumed exactly.
#include <gtest/gtest.h>

#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <thread>
#include <vector>

#include "crash_runs.hpp"

extern char** environ;

namespace FEC_TEST_UNIT {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

// Under the build tree rather than /tmp, which may be a tmpfs: on a disk a checkpoint write
// (with its fsyncs) lasts long enough for the kills aimed at it to land inside it.
fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::path(FEC_CRASH_SCRATCH) / ("fec_kill_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

pid_t spawn_worker(const std::string& mode, const fs::path& dir, std::int64_t steps) {
  const std::string exe = FEC_CRASH_WORKER, d = dir.string(), s = std::to_string(steps);
  std::vector<char*> argv{const_cast<char*>(exe.c_str()), const_cast<char*>(mode.c_str()),
                          const_cast<char*>(d.c_str()), const_cast<char*>(s.c_str()), nullptr};
  pid_t pid = -1;
  const int rc = ::posix_spawn(&pid, exe.c_str(), nullptr, nullptr, argv.data(), environ);
  if (rc != 0) ADD_FAILURE() << "posix_spawn(" << exe << ") failed: " << rc;
  return pid;
}

// Waits for the process; its exit code, or -signal when a signal ended it.
int wait_for(pid_t pid) {
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
}

bool exited(pid_t pid, int& code) {
  int status = 0;
  if (::waitpid(pid, &status, WNOHANG) != pid) return false;
  code = WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
  return true;
}

// A checkpoint temporary of the writer `pid` (0: of any writer) in `dir`.
bool has_temporary(const fs::path& dir, pid_t pid = 0) {
  const std::string mark = std::string(fec::io::detail::temporary_infix) + (pid ? std::to_string(pid) + "-" : "");
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string().find(mark) != std::string::npos) return true;
  return false;
}

// The inode of the checkpoint (0 when there is none): each committed write renames a new file
// over it, so a new inode is a checkpoint written since.
ino_t inode_of(const fs::path& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0 ? st.st_ino : 0;
}

std::string bytes_of(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

struct KillStats {
  int kills = 0, mid_write = 0, resumed_loads = 0;
};

// Runs `mode` to `steps` in a fresh folder, killing it `kills` times first; returns the stats
// and leaves the final checkpoint in `dir`.
KillStats kill_and_resume(const std::string& mode, const fs::path& dir, std::int64_t steps, int kills,
                          std::uint64_t seed) {
  KillStats stats;
  fec::Generator gen(seed);
  std::int64_t last_step = 0;
  const fs::path ckpt = fec::testing::crash::checkpoint_in(dir);
  for (int k = 0; k < kills; ++k) {
    const pid_t pid = spawn_worker(mode, dir, steps);
    if (pid < 0) return stats;
    int code = 0;
    bool done = false;
    // Every kill waits for one checkpoint of this worker to be committed first, so that each
    // start makes progress whatever the machine's speed (an ASan build is several times slower).
    const ino_t before = inode_of(ckpt);
    const auto deadline = std::chrono::steady_clock::now() + 60s;
    while (inode_of(ckpt) == before && !(done = exited(pid, code)) && std::chrono::steady_clock::now() < deadline) {
    }
    if (!done && k % 2 == 1) {  // during the next checkpoint write: as soon as its temporary appears
      while (!has_temporary(dir, pid) && !(done = exited(pid, code)) && std::chrono::steady_clock::now() < deadline) {
      }
    } else if (!done) {  // anywhere: a random 0 to 15 ms later
      std::this_thread::sleep_for(std::chrono::microseconds(gen.integer(0, 15000)));
      done = exited(pid, code);
    }
    if (done) {  // finished (or failed) before the kill
      EXPECT_EQ(code, 0) << mode << ": the worker failed on start " << k;
      break;
    }
    ::kill(pid, SIGKILL);
    EXPECT_EQ(wait_for(pid), -SIGKILL);
    ++stats.kills;
    if (has_temporary(dir, pid)) ++stats.mid_write;
    std::int64_t step = -1;
    try {
      step = fec::testing::crash::load_step(mode, ckpt, dir / "probe");
      ++stats.resumed_loads;
    } catch (const std::exception& e) {
      ADD_FAILURE() << mode << ": after kill " << k << " the checkpoint does not load: " << e.what();
    }
    EXPECT_GT(step, last_step) << mode << ": no checkpoint step beyond the last after kill " << k;
    last_step = step;
  }
  const pid_t pid = spawn_worker(mode, dir, steps);  // the rest, uninterrupted
  EXPECT_EQ(wait_for(pid), 0) << mode << ": the last resume failed";
  return stats;
}

void check_kills(const std::string& mode, std::int64_t steps) {
  const fs::path ref = fresh_dir(mode + "_ref"), killed = fresh_dir(mode + "_killed");
  ASSERT_EQ(wait_for(spawn_worker(mode, ref, steps)), 0) << mode << ": the uninterrupted run failed";
  const KillStats s = kill_and_resume(mode, killed, steps, 24, 2026);
  std::printf("%s: %d kills, %d of them mid-write, %d checkpoints loaded after a kill\n", mode.c_str(), s.kills,
              s.mid_write, s.resumed_loads);
  EXPECT_GE(s.kills, 20) << mode << ": the run finished before 20 kills";
  EXPECT_GE(s.mid_write, 3) << mode << ": too few kills landed during a checkpoint write";
  EXPECT_EQ(s.resumed_loads, s.kills) << mode << ": every kill follows a committed checkpoint";
  const std::string a = bytes_of(fec::testing::crash::checkpoint_in(ref)),
                    b = bytes_of(fec::testing::crash::checkpoint_in(killed));
  EXPECT_FALSE(a.empty());
  EXPECT_TRUE(a == b) << mode << ": the final checkpoint after " << s.kills
                      << " kills differs from the uninterrupted run's (" << a.size() << " vs " << b.size()
                      << " bytes)";
  EXPECT_FALSE(has_temporary(killed)) << mode << ": a stray temporary outlived the last write";
  fs::remove_all(ref);
  fs::remove_all(killed);
}

// The runs are long enough (1.6 and 2.4 s uninterrupted here, at 0.2 and 8 ms a step) that
// 24 starts, each of at most two checkpoint intervals and 15 ms, do not reach the end even on
// a machine twice as fast.
TEST(KillResume, Td3WithItsReplayBufferSurvivesSigkillsBitwise) { check_kills("td3", 8000); }

TEST(KillResume, DiffusionTrainerSurvivesSigkillsBitwise) { check_kills("diffusion", 300); }

}  // namespace FEC_TEST_UNIT
