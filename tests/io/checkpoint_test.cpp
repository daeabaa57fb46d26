// Tests of fec/io/checkpoint.hpp: (1) round trip of every part and the file layout;
// (2) crash safety: a write that fails mid-way (the file-size limit makes write() fail
// after part of the file is on disk) and a process killed mid-write (SIGXFSZ in a forked
// child) both leave the previous checkpoint intact and loadable; (3) resuming training
// from a checkpoint is bitwise identical to the uninterrupted run, float and double;
// (4) bad input: truncated files, wrong model keys, optimizer state for another parameter
// count, corrupt generator entries, malformed metadata: clear errors naming the file,
// targets unchanged.
#include "fec/io/checkpoint.hpp"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <cstring>
#include <fstream>
#include <functional>
#include <memory>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "checkpoint_test_model.hpp"
#include "fec/io/tensor_file.hpp"
#include "io_test_util.hpp"
#include "support/expect_error.hpp"

namespace fec::io {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using test::Net;
using test::read_file;
using test::TempDir;
using test::Trainer;
using testing::throws_with;

template <std::floating_point T>
::testing::AssertionResult same_dict(const std::map<std::string, Tensor<T>>& a,
                                     const std::map<std::string, Tensor<T>>& b) {
  if (a.size() != b.size()) return ::testing::AssertionFailure() << a.size() << " vs " << b.size() << " entries";
  for (const auto& [name, t] : a) {
    auto it = b.find(name);
    if (it == b.end()) return ::testing::AssertionFailure() << name << " missing";
    if (!bitwise_equal(t, it->second)) return ::testing::AssertionFailure() << name << " differs";
  }
  return ::testing::AssertionSuccess();
}

/// Everything a run's future depends on, bitwise.
template <std::floating_point T>
::testing::AssertionResult same_run(Trainer<T>& a, Trainer<T>& b) {
  if (auto r = same_dict(nn::state_dict<T>(a.net), nn::state_dict<T>(b.net)); !r) return r << " (model)";
  if (auto r = same_dict(a.opt.state_dict(), b.opt.state_dict()); !r) return r << " (optimizer)";
  if (auto r = same_dict(a.sched.template state_dict<double>(), b.sched.template state_dict<double>()); !r)
    return r << " (scheduler)";
  if (!(a.data.snapshot() == b.data.snapshot())) return ::testing::AssertionFailure() << "data generator differs";
  if (!(a.net.drop.generator().snapshot() == b.net.drop.generator().snapshot()))
    return ::testing::AssertionFailure() << "dropout generator differs";
  if (a.step != b.step) return ::testing::AssertionFailure() << "step " << a.step << " vs " << b.step;
  return ::testing::AssertionSuccess();
}

// ---------------------------------------------------------------------------------------
// Raw access, to build damaged checkpoints from good ones.

struct RawEntry {
  Dtype dtype;
  Shape shape;
  std::vector<std::byte> bytes;
};
struct RawFile {
  std::map<std::string, RawEntry> entries;
  std::map<std::string, std::string> metadata;
};

RawFile read_raw(const std::filesystem::path& path) {
  const auto f = SafetensorsFile::open(path);
  RawFile out{{}, f.metadata()};
  for (const auto& e : f.entries()) out.entries[e.name] = {e.dtype, e.shape, f.read_raw(e.name)};
  return out;
}
void write_raw(const std::filesystem::path& path, const RawFile& raw) {
  SafetensorsWriter w;
  for (const auto& [name, e] : raw.entries) w.add(name, e.dtype, e.shape, e.bytes);
  for (const auto& [k, v] : raw.metadata) w.set_metadata(k, v);
  w.write(path);
}
template <class V>
std::vector<std::byte> bytes_of(std::initializer_list<V> values) {
  std::vector<std::byte> out(values.size() * sizeof(V));
  std::memcpy(out.data(), std::data(values), out.size());
  return out;
}

// ---------------------------------------------------------------------------------------
// (1) Round trip

TEST(Checkpoint, RoundTripRestoresEveryPartExactly) {
  TempDir dir;
  const auto path = dir / "ckpt.safetensors";
  Trainer<float> a(1);
  a.train(25);  // an odd number of steps leaves a Box-Muller spare pending
  ASSERT_TRUE(a.data.snapshot().has_spare_normal);
  const nlohmann::json meta = {{"run", "unit"}, {"lr", 3e-3}, {"layers", {6, 24, 3}}, {"note", "ünïcode"}};
  save_checkpoint<float>(path, a.checkpoint(meta));
  EXPECT_EQ(dir.listing(), std::vector<std::string>{"ckpt.safetensors"});

  Trainer<float> b(77);
  ASSERT_FALSE(same_run(a, b));
  const CheckpointInfo info = load_checkpoint<float>(path, b.targets());
  b.step = info.step;
  EXPECT_TRUE(same_run(a, b));
  EXPECT_EQ(info.step, 25);
  EXPECT_EQ(info.metadata, meta);
  EXPECT_EQ(info.format_version, checkpoint_format_version);
  EXPECT_EQ(info.fec_version, library_version);
  EXPECT_EQ(info.dtype, "F32");
  EXPECT_EQ(info.optimizer, "AdamW");
  EXPECT_EQ(info.scheduler, "WarmupCosineLR");
  EXPECT_EQ(info.generators, (std::vector<std::string>{"data", "dropout"}));
  // The one-model shorthands are the parts named "model", "optimizer" and "scheduler".
  EXPECT_EQ(info.modules, std::vector<std::string>{"model"});
  EXPECT_EQ(info.optimizers, (std::map<std::string, std::string>{{"optimizer", "AdamW"}}));
  EXPECT_EQ(info.schedulers, (std::map<std::string, std::string>{{"scheduler", "WarmupCosineLR"}}));
  EXPECT_TRUE(info.tensors.empty());
  EXPECT_EQ(b.opt.lr(), a.opt.lr());

  const CheckpointInfo peek = read_checkpoint_info(path);
  EXPECT_EQ(peek.step, 25);
  EXPECT_EQ(peek.metadata, meta);
}

TEST(Checkpoint, LayoutStoresGeneratorWordsAndStepExactly) {
  TempDir dir;
  const auto path = dir / "ckpt.safetensors";
  Trainer<double> a(2);
  a.train(3);
  (void)a.data.normal();
  save_checkpoint<double>(path, a.checkpoint());
  const auto f = SafetensorsFile::open(path);
  EXPECT_EQ(f.entry("module/model/fc1.weight").dtype, Dtype::f64);
  EXPECT_EQ(f.entry("module/model/bn.num_batches_tracked").shape, Shape{});
  EXPECT_EQ(f.entry("optim/optimizer/state.0.max_exp_avg_sq").dtype, Dtype::f64);
  EXPECT_TRUE(f.contains("optim/optimizer/group.0.lr"));
  EXPECT_EQ(f.entry("sched/scheduler/last_step").dtype, Dtype::f64);
  EXPECT_EQ(f.entry("rng/data/state").dtype, Dtype::u64);
  EXPECT_EQ(f.entry("rng/data/state").shape, Shape{4});
  EXPECT_EQ(f.entry("rng/data/has_spare_normal").dtype, Dtype::boolean);
  EXPECT_EQ(f.entry("rng/data/spare_normal").dtype, Dtype::f64);
  EXPECT_EQ(f.entry("step").dtype, Dtype::i64);

  const Generator::Snapshot s = a.data.snapshot();
  const auto words = f.read_as<std::uint64_t>("rng/data/state");
  EXPECT_TRUE(std::equal(words.begin(), words.end(), s.state.begin()));
  EXPECT_EQ(std::bit_cast<std::uint64_t>(f.read_as<double>("rng/data/spare_normal")[0]),
            std::bit_cast<std::uint64_t>(s.spare_normal));
  EXPECT_EQ(f.read_as<std::int64_t>("step")[0], 3);

  const auto j = nlohmann::json::parse(f.metadata().at(std::string(checkpoint_metadata_key)));
  EXPECT_EQ(j["format_version"], checkpoint_format_version);
  EXPECT_EQ(j["fec_version"], library_version);
  EXPECT_EQ(j["dtype"], "F64");
  EXPECT_EQ(j["modules"], nlohmann::json::array({"model"}));
  EXPECT_EQ(j["optimizers"], nlohmann::json({{"optimizer", "AdamW"}}));
  EXPECT_EQ(j["generators"], nlohmann::json::array({"data", "dropout"}));
}

TEST(Checkpoint, StepBeyondFloatPrecisionAndWordsWithHighBitsSurvive) {
  TempDir dir;
  const auto path = dir / "ckpt.safetensors";
  Generator init(3);
  Net<float> net(init);
  Generator g(0);
  g.restore({{~std::uint64_t{0}, std::uint64_t{1} << 63, 0x0123456789abcdefULL, 1}, true, -0.0});
  const std::int64_t step = (std::int64_t{1} << 53) + 1;  // not a double, let alone a float
  // A float run's scheduler past 2^24 steps: last_step is stored in F64, so it stays exact.
  optim::AdamW<float> opt(nn::parameters<float>(net));
  optim::StepLR sched(opt, {.step_size = 1000, .gamma = 0.5});
  const index_t far = (index_t{1} << 24) + 1;
  sched.load_state_dict<double>({{"last_step", Tensor<double>::scalar(static_cast<double>(far))},
                                 {"base_lr.0", Tensor<double>::scalar(opt.lr())}});
  save_checkpoint<float>(path, {.module = net, .scheduler = &sched, .generators = {{"g", &g}}, .step = step});
  Generator h(5);
  Net<float> other(init);
  optim::AdamW<float> opt2(nn::parameters<float>(other));
  optim::StepLR sched2(opt2, {.step_size = 1000, .gamma = 0.5});
  const auto info = load_checkpoint<float>(path, {.module = other, .scheduler = &sched2, .generators = {{"g", &h}}});
  EXPECT_EQ(sched2.last_step(), far);
  EXPECT_EQ(info.step, step);
  EXPECT_TRUE(h.snapshot() == g.snapshot());
  EXPECT_TRUE(std::signbit(h.snapshot().spare_normal));
  EXPECT_EQ(h(), g());
  EXPECT_FALSE(info.optimizer.has_value());
}

TEST(Checkpoint, LibraryVersionMatchesTheProjectVersion) {
  std::ifstream cmake(std::filesystem::path(FEC_TEST_DATA_DIR) / ".." / ".." / "CMakeLists.txt");
  ASSERT_TRUE(cmake.is_open());
  std::stringstream text;
  text << cmake.rdbuf();
  std::smatch m;
  const std::string s = text.str();
  ASSERT_TRUE(std::regex_search(s, m, std::regex(R"(project\(fec\s+VERSION\s+([0-9.]+))")));
  EXPECT_EQ(m[1].str(), library_version);
}

TEST(Checkpoint, NonStrictLoadSkipsPartsWithoutTarget) {
  TempDir dir;
  const auto path = dir / "ckpt.safetensors";
  Trainer<float> a(4);
  a.train(5);
  save_checkpoint<float>(path, a.checkpoint());
  Generator init(9);
  Net<float> eval_net(init);
  EXPECT_TRUE(throws_with<ValueError>([&] { load_checkpoint<float>(path, {.module = eval_net}); },
                                      {path.string(), "holds optimizer 'optimizer' (AdamW) but no target",
                                       "scheduler 'scheduler' (WarmupCosineLR)", "generator 'data'",
                                       "strict = false skips it"}));
  load_checkpoint<float>(path, {.module = eval_net, .strict = false});
  EXPECT_TRUE(same_dict(nn::state_dict<float>(a.net), nn::state_dict<float>(eval_net)));
}

// ---------------------------------------------------------------------------------------
// (2) Crash safety

/// Lowers the file-size limit (RLIMIT_FSIZE) for this process while alive; write() past
/// it fails with EFBIG (SIGXFSZ is ignored meanwhile) after the bytes below it are written.
class FileSizeLimit {
 public:
  explicit FileSizeLimit(rlim_t bytes) {
    ::getrlimit(RLIMIT_FSIZE, &old_);
    old_handler_ = ::signal(SIGXFSZ, SIG_IGN);
    rlimit lim = old_;
    lim.rlim_cur = bytes;
    ok_ = ::setrlimit(RLIMIT_FSIZE, &lim) == 0;
  }
  ~FileSizeLimit() {
    ::setrlimit(RLIMIT_FSIZE, &old_);
    ::signal(SIGXFSZ, old_handler_);
  }
  bool ok() const { return ok_; }

 private:
  rlimit old_{};
  sighandler_t old_handler_;
  bool ok_ = false;
};

/// A bigger model than Net, so the checkpoint spans several of AtomicFile's 64 KiB flushes.
struct Wide : nn::Module {
  nn::Linear<float> fc;
  explicit Wide(Generator& g) : fc({.in = 200, .out = 200}, g) {}
  void visit(nn::Visitor<float>& v) { v.module("fc", fc); }
};

TEST(CheckpointCrashSafety, WriteFailingMidwayLeavesPreviousCheckpointAndNoTemporary) {
  TempDir dir;
  const auto path = dir / "ckpt.safetensors";
  Trainer<float> a(5);
  a.train(10);
  save_checkpoint<float>(path, a.checkpoint({{"good", true}}));
  const auto good_bytes = read_file(path);

  Generator g(6);
  Wide wide(g);  // ~160 KB of weights
  {
    FileSizeLimit limit(100'000);
    ASSERT_TRUE(limit.ok());
    // The failure comes from write(): bytes were already in the temporary (the partial-write path).
    EXPECT_TRUE(throws_with<IoError>([&] { save_checkpoint<float>(path, {.module = wide, .step = 11}); },
                                     {"AtomicFile::write()", "ckpt.safetensors", "File too large"}));
  }
  EXPECT_EQ(dir.listing(), std::vector<std::string>{"ckpt.safetensors"});  // no temporary behind
  EXPECT_EQ(read_file(path), good_bytes);
  Trainer<float> b(50);
  b.resume(path);
  EXPECT_TRUE(same_run(a, b));
  EXPECT_EQ(read_checkpoint_info(path).metadata["good"], true);
}

/// A module whose state cannot be listed: serialising it throws before the file is touched.
struct Exploding : nn::Module {
  void visit(nn::Visitor<float>&) { throw std::runtime_error("state unavailable"); }
};

TEST(CheckpointCrashSafety, ThrowingModuleLeavesPreviousCheckpoint) {
  TempDir dir;
  const auto path = dir / "ckpt.safetensors";
  Trainer<float> a(7);
  a.train(4);
  save_checkpoint<float>(path, a.checkpoint());
  const auto good_bytes = read_file(path);
  Exploding bad;
  EXPECT_THROW(save_checkpoint<float>(path, {.module = bad}), std::runtime_error);
  EXPECT_EQ(read_file(path), good_bytes);
  EXPECT_EQ(dir.listing(), std::vector<std::string>{"ckpt.safetensors"});
}

TEST(CheckpointCrashSafety, ProcessKilledMidWriteLeavesPreviousCheckpointIntact) {
  TempDir dir;
  const auto path = dir / "ckpt.safetensors";
  Trainer<float> a(8);
  a.train(6);
  save_checkpoint<float>(path, a.checkpoint());
  const auto good_bytes = read_file(path);
  Generator g(9);
  Wide wide(g);

  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    // The kernel kills the child with SIGXFSZ (default action) at the first write past
    // 100 KB, in the middle of writing the temporary: a real crash mid-write.
    rlimit no_core{0, 0};
    ::setrlimit(RLIMIT_CORE, &no_core);
    ::signal(SIGXFSZ, SIG_DFL);
    rlimit lim{};
    ::getrlimit(RLIMIT_FSIZE, &lim);
    lim.rlim_cur = 100'000;
    ::setrlimit(RLIMIT_FSIZE, &lim);
    try {
      save_checkpoint<float>(path, {.module = wide, .step = 1});
    } catch (...) {
      ::_exit(3);
    }
    ::_exit(0);  // not reached when the limit works
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status)) << "child exited with " << (WIFEXITED(status) ? WEXITSTATUS(status) : -1);
  EXPECT_EQ(WTERMSIG(status), SIGXFSZ);

  EXPECT_EQ(read_file(path), good_bytes);
  Trainer<float> b(80);
  b.resume(path);
  EXPECT_TRUE(same_run(a, b));
  // The killed writer's only trace is its temporary (atomic_file.hpp), partly written.
  std::vector<std::string> names = dir.listing();
  std::sort(names.begin(), names.end());
  ASSERT_EQ(names.size(), 2u);
  EXPECT_EQ(names[0].rfind(".ckpt.safetensors.fec-tmp-" + std::to_string(child) + "-", 0), 0u) << names[0];
  EXPECT_EQ(std::filesystem::file_size(dir / names[0]), 100'000u);
  // The next successful save of the same checkpoint removes it.
  save_checkpoint<float>(path, a.checkpoint());
  EXPECT_EQ(dir.listing(), std::vector<std::string>{"ckpt.safetensors"});
}

// ---------------------------------------------------------------------------------------
// (3) Resume equivalence

template <class T>
class CheckpointResume : public ::testing::Test {};
using Scalars = ::testing::Types<float, double>;
TYPED_TEST_SUITE(CheckpointResume, Scalars);

TYPED_TEST(CheckpointResume, ResumedRunIsBitwiseIdenticalToUninterruptedRun) {
  using T = TypeParam;
  constexpr std::int64_t total = Trainer<T>::total_steps;
  TempDir dir;
  const auto t0 = std::chrono::steady_clock::now();
  const std::clock_t c0 = std::clock();

  Trainer<T> uninterrupted(42);
  uninterrupted.train(total);

  // k inside the warm-up (odd: a Box-Muller spare is pending) and at the midpoint.
  for (const std::int64_t k : {std::int64_t{27}, total / 2}) {
    SCOPED_TRACE("checkpoint at step " + std::to_string(k));
    const auto path = dir / ("step" + std::to_string(k) + ".safetensors");
    {
      Trainer<T> first(42);
      first.train(k);
      save_checkpoint<T>(path, first.checkpoint({{"k", k}}));
    }  // everything of the first run is gone

    Trainer<T> resumed(1234);  // another seed: other weights, dropout stream and data
    ASSERT_FALSE(same_dict(nn::state_dict<T>(resumed.net), nn::state_dict<T>(uninterrupted.net)));
    resumed.resume(path);
    EXPECT_EQ(resumed.step, k);
    resumed.train(total - k);
    EXPECT_TRUE(same_run(uninterrupted, resumed));

    if (k != total / 2) continue;
    // Control: the same resume without the data generator's state diverges, so the
    // comparison above can fail.
    Trainer<T> partial(1234);
    load_checkpoint<T>(path, {.module = partial.net, .optimizer = &partial.opt, .scheduler = &partial.sched,
                              .generators = {{"dropout", &partial.net.drop.generator()}}, .strict = false});
    partial.step = k;
    partial.train(total - k);
    EXPECT_FALSE(same_dict(nn::state_dict<T>(partial.net), nn::state_dict<T>(uninterrupted.net)));
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double cpu = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
  std::printf("[ resume ] %s: %lld training steps in %.2f s wall, %.2f s process CPU, %d thread(s)\n",
              sizeof(T) == 4 ? "float" : "double", static_cast<long long>(3 * total + total / 2), seconds, cpu,
              num_threads());
}

// ---------------------------------------------------------------------------------------
// (4) Bad input

class CheckpointBadInput : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = dir_ / "good.safetensors";
    Trainer<float> a(11);
    a.train(8);
    (void)a.data.normal();
    save_checkpoint<float>(path_, a.checkpoint());
  }
  /// A fresh trainer, to load into; `before_` holds its state for the "unchanged" checks.
  Trainer<float>& target() {
    target_ = std::make_unique<Trainer<float>>(99);
    target_->train(2);
    before_ = std::make_unique<Trainer<float>>(99);
    before_->train(2);
    return *target_;
  }
  ::testing::AssertionResult target_unchanged() { return same_run(*before_, *target_); }
  std::filesystem::path damaged(const std::string& name, const std::function<void(RawFile&)>& damage) {
    RawFile raw = read_raw(path_);
    damage(raw);
    const auto p = dir_ / name;
    write_raw(p, raw);
    return p;
  }
  std::string& meta(RawFile& raw) { return raw.metadata.at(std::string(checkpoint_metadata_key)); }

  TempDir dir_;
  std::filesystem::path path_;
  std::unique_ptr<Trainer<float>> target_, before_;
};

TEST_F(CheckpointBadInput, TruncatedFileIsIoErrorNamingItAndChangesNothing) {
  const auto bytes = read_file(path_);
  for (const std::size_t keep : {std::size_t{5}, std::size_t{100}, bytes.size() / 2, bytes.size() - 1}) {
    const auto p = dir_ / ("cut" + std::to_string(keep) + ".safetensors");
    test::write_file(p, std::vector<std::byte>(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(keep)));
    Trainer<float>& t = target();
    EXPECT_TRUE(throws_with<IoError>([&] { t.resume(p); }, {p.string(), "truncated"})) << keep;
    EXPECT_TRUE(target_unchanged());
  }
  EXPECT_TRUE(throws_with<IoError>([&] { read_checkpoint_info(dir_ / "missing.safetensors"); },
                                   {"missing.safetensors"}));
}

TEST_F(CheckpointBadInput, WrongModelKeysAreValueErrorNamingFileAndKeys) {
  Generator g(1);
  Net<float> narrow(g, /*hidden=*/16);
  const auto before = nn::state_dict<float>(narrow);
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { load_checkpoint<float>(path_, {.module = narrow, .strict = false}); },
      {"load_checkpoint()", path_.string(), "module 'model' state does not fit", "mis-shaped keys (7)",
       "fc1.weight (module [16, 6], file [24, 6])"}));
  EXPECT_TRUE(same_dict(before, nn::state_dict<float>(narrow)));

  Wide other(g);
  EXPECT_TRUE(throws_with<ValueError>([&] { load_checkpoint<float>(path_, {.module = other, .strict = false}); },
                                      {path_.string(), "missing keys (2): fc.weight fc.bias",
                                       "unexpected keys (9)"}));
}

TEST_F(CheckpointBadInput, OptimizerForAnotherParameterCountRollsBackTheModel) {
  Trainer<float>& t = target();
  // An optimizer over fc1's parameters only: the model would load, the optimizer refuses,
  // and the model must be put back.
  optim::AdamW<float> small({t.net.fc1.weight().var(), t.net.fc1.bias().var()}, {.amsgrad = true});
  const auto small_before = small.state_dict();
  EXPECT_TRUE(throws_with<ValueError>(
      [&] {
        load_checkpoint<float>(path_, {.module = t.net, .optimizer = &small, .scheduler = &t.sched,
                                       .generators = {{"data", &t.data}, {"dropout", &t.net.drop.generator()}}});
      },
      {path_.string(), "optimizer 'optimizer' state does not fit", "the optimizer has 2 parameter(s)",
       "group.0.num_params"}));
  EXPECT_TRUE(target_unchanged());
  EXPECT_TRUE(same_dict(small_before, small.state_dict()));

  optim::Adam<float> adam(nn::parameters<float>(t.net));
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { load_checkpoint<float>(path_, {.module = t.net, .optimizer = &adam, .strict = false}); },
      {path_.string(), "optimizer state of AdamW, the target is Adam"}));
  EXPECT_TRUE(target_unchanged());
}

TEST_F(CheckpointBadInput, SchedulerThatRefusesRollsBackModelAndOptimizer) {
  Trainer<float>& t = target();
  // A scheduler over a two-group optimizer does not take the one-group state.
  optim::AdamW<float> two({{.params = {t.net.fc1.weight().var()}}, {.params = {t.net.fc2.weight().var()}}});
  optim::WarmupCosineLR sched2(two, {.total_steps = 10});
  EXPECT_TRUE(throws_with<ValueError>(
      [&] {
        load_checkpoint<float>(path_, {.module = t.net, .optimizer = &t.opt, .scheduler = &sched2,
                                       .generators = {{"data", &t.data}, {"dropout", &t.net.drop.generator()}}});
      },
      {path_.string(), "scheduler 'scheduler' state does not fit", "base_lr.1: missing"}));
  EXPECT_TRUE(target_unchanged());
}

TEST_F(CheckpointBadInput, CorruptGeneratorEntriesAreParseErrorsNamingFileAndEntry) {
  struct Case {
    const char* name;
    std::function<void(RawFile&)> damage;
    const char* expect;
  };
  const std::vector<Case> cases = {
      {"zero_state", [](RawFile& r) { r.entries["rng/data/state"].bytes.assign(32, std::byte{0}); },
       "rng/data/state: all four words are zero"},
      {"wrong_dtype",
       [](RawFile& r) { r.entries["rng/data/state"].dtype = Dtype::i64; },
       "rng/data/state: dtype I64, expected U64"},
      {"wrong_shape",
       [](RawFile& r) {
         auto& e = r.entries["rng/dropout/state"];
         e.shape = {2, 2};
       },
       "rng/dropout/state: shape [2, 2], expected [4]"},
      {"bad_bool", [](RawFile& r) { r.entries["rng/data/has_spare_normal"].bytes = {std::byte{2}}; },
       "BOOL element 0 has byte value 2"},
      {"missing_field", [](RawFile& r) { r.entries.erase("rng/data/spare_normal"); },
       "rng/data/spare_normal: missing"},
      {"unlisted_generator",
       [](RawFile& r) { r.entries["rng/extra/state"] = r.entries["rng/data/state"]; },
       "rng/extra/state: unexpected entry"},
      {"spare_as_float",
       [](RawFile& r) { r.entries["rng/data/spare_normal"] = {Dtype::f32, {}, bytes_of({1.5f})}; },
       "rng/data/spare_normal: dtype F32, expected F64"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    const auto p = damaged(std::string(c.name) + ".safetensors", c.damage);
    Trainer<float>& t = target();
    EXPECT_TRUE(throws_with<ParseError>([&] { t.resume(p); }, {p.string(), c.expect}));
    EXPECT_TRUE(target_unchanged());
  }
}

TEST_F(CheckpointBadInput, MalformedEntriesAndMetadataAreParseErrors) {
  struct Case {
    const char* name;
    std::function<void(RawFile&)> damage;
    const char* expect;
  };
  auto edit_json = [this](std::function<void(nlohmann::json&)> f) {
    return [this, f](RawFile& r) {
      auto j = nlohmann::json::parse(meta(r));
      f(j);
      meta(r) = j.dump();
    };
  };
  const std::vector<Case> cases = {
      {"no_metadata", [](RawFile& r) { r.metadata.clear(); }, "not an fec checkpoint"},
      {"bad_json", [this](RawFile& r) { meta(r) = "{\"format_version\": 1,"; }, "is not valid JSON"},
      {"newer_format", edit_json([](auto& j) { j["format_version"] = 3; }), "format_version 3 is not supported"},
      {"format_1", edit_json([](auto& j) { j["format_version"] = 1; }), "format_version 1 is not supported"},
      {"no_fec_version", edit_json([](auto& j) { j.erase("fec_version"); }), "\"fec_version\" must be a string"},
      {"bad_dtype", edit_json([](auto& j) { j["dtype"] = "BF16"; }), "neither F32 nor F64"},
      {"no_step", [](RawFile& r) { r.entries.erase("step"); }, "step: missing"},
      {"negative_step", [](RawFile& r) { r.entries["step"].bytes = bytes_of({std::int64_t{-3}}); },
       "step: -3 is negative"},
      {"step_as_float", [](RawFile& r) { r.entries["step"] = {Dtype::f32, {}, bytes_of({8.0f})}; },
       "step: dtype F32, expected I64"},
      {"sched_as_float",
       [](RawFile& r) { r.entries["sched/scheduler/last_step"] = {Dtype::f32, {}, bytes_of({8.0f})}; },
       "sched/scheduler/last_step: dtype F32, expected F64"},
      {"model_as_f16",
       [](RawFile& r) { r.entries["module/model/fc2.bias"] = {Dtype::f16, {3}, std::vector<std::byte>(6)}; },
       "module/model/fc2.bias: dtype F16, expected F32"},
      {"unlisted_module", [](RawFile& r) { r.entries["module/critic/w"] = r.entries["step"]; },
       "module/critic/w: unexpected entry (the metadata lists no module 'critic')"},
      {"no_key", [](RawFile& r) { r.entries["module/model"] = r.entries["step"]; }, "module/model: unexpected entry"},
      {"listed_tensor_missing", edit_json([](auto& j) { j["tensors"] = nlohmann::json::array({"replay"}); }), "tensor/replay: missing"},
      {"listed_optimizer_without_state", edit_json([](auto& j) { j["optimizers"]["critic"] = "Adam"; }),
       "the metadata lists optimizer 'critic' (Adam) but no entry holds its state"},
      {"bad_name", edit_json([](auto& j) { j["modules"] = nlohmann::json::array({"a/b"}); }), "name 'a/b' must be non-empty"},
      {"twice_listed", edit_json([](auto& j) { j["modules"] = nlohmann::json::array({"model", "model"}); }), "lists 'model' twice"},
      {"stray_entry", [](RawFile& r) { r.entries["weights"] = r.entries["step"]; }, "weights: unexpected entry"},
      {"optim_unlisted", edit_json([](auto& j) { j["optimizers"] = nlohmann::json::object(); }),
       "unexpected entry (the metadata lists no optimizer 'optimizer')"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    const auto p = damaged(std::string(c.name) + ".safetensors", c.damage);
    Trainer<float>& t = target();
    EXPECT_TRUE(throws_with<ParseError>([&] { t.resume(p); }, {p.string(), c.expect}));
    EXPECT_TRUE(target_unchanged());
  }
}

TEST_F(CheckpointBadInput, OtherScalarTypeAndMissingPartsAreValueErrors) {
  Generator g(3);
  Net<double> wide_t(g);
  EXPECT_TRUE(throws_with<ValueError>([&] { load_checkpoint<double>(path_, {.module = wide_t, .strict = false}); },
                                      {path_.string(), "holds F32 state", "T = float, not T = double"}));
  Trainer<float>& t = target();
  Generator extra(4);
  EXPECT_TRUE(throws_with<ValueError>(
      [&] {
        load_checkpoint<float>(path_, {.module = t.net, .optimizer = &t.opt, .scheduler = &t.sched,
                                       .generators = {{"data", &t.data}, {"noise", &extra}}});
      },
      {path_.string(), "generator 'noise' was given but the checkpoint holds no generator of that name (it holds: 'data', 'dropout')",
       "generator 'dropout' but no target"}));
  EXPECT_TRUE(target_unchanged());

  // A checkpoint saved without scheduler does not restore one.
  const auto p = dir_ / "nosched.safetensors";
  save_checkpoint<float>(p, {.module = t.net, .optimizer = &t.opt, .step = 2});
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { load_checkpoint<float>(p, {.module = t.net, .optimizer = &t.opt, .scheduler = &t.sched}); },
      {p.string(), "scheduler 'scheduler' was given but the checkpoint holds no scheduler of that name (it holds: none)"}));

  // A plain state dict is not a checkpoint.
  const auto sd = dir_ / "plain.safetensors";
  save_tensors<float>(sd, nn::state_dict<float>(t.net));
  EXPECT_TRUE(throws_with<ParseError>([&] { t.resume(sd); }, {sd.string(), "not an fec checkpoint"}));
  EXPECT_TRUE(target_unchanged());
}

TEST_F(CheckpointBadInput, BadSaveArgumentsThrowBeforeWriting) {
  Trainer<float>& t = target();
  const auto p = dir_ / "never.safetensors";
  Generator g(1);
  EXPECT_TRUE(throws_with<ValueError>([&] { save_checkpoint<float>(p, {}); }, {p.string(), "a module is required"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { save_checkpoint<float>(p, {.module = t.net, .step = -1}); },
                                      {"step must be >= 0, got -1"}));
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { save_checkpoint<float>(p, {.module = t.net, .generators = {{"a", &g}, {"a", &g}}}); },
      {"generator name 'a' appears twice"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { save_checkpoint<float>(p, {.module = t.net, .generators = {{"", &g}}}); },
                                      {"generator name '' must be non-empty"}));
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { save_checkpoint<float>(p, {.module = t.net, .generators = {{"n", nullptr}}}); }, {"generator 'n' is null"}));
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { save_checkpoint<float>(p, {.module = t.net, .metadata = {{"bad", std::string("\xff\xfe")}}}); },
      {"metadata cannot be written as JSON"}));
  EXPECT_FALSE(std::filesystem::exists(p));
  EXPECT_TRUE(throws_with<ValueError>([&] { load_checkpoint<float>(path_, {}); }, {"a module is required"}));
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec::io
