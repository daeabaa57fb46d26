// Tests of fec/io/checkpoint.hpp with many named parts, the shape of a TD3 run: an actor, a
// twin-critic module, their targets (Polyak-averaged), two optimizers (Adam, AdamW), an lr
// scheduler, a replay buffer kept as an extra tensor, and two generators (data, target
// noise). Resuming from a checkpoint taken at step k is bitwise the uninterrupted run, in
// float and double; names given but not stored (or stored but not given) are clear errors;
// a part that refuses rolls the others back.
#include <gtest/gtest.h>

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "fec/core.hpp"
#include "fec/io/checkpoint.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/module.hpp"
#include "fec/ops/reduce.hpp"
#include "fec/optim.hpp"
#include "io_test_util.hpp"
#include "support/expect_error.hpp"

namespace fec::io {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using test::TempDir;
using testing::throws_with;

constexpr index_t obs_dim = 3, act_dim = 2, capacity = 24, batch = 8;

template <std::floating_point T>
struct Actor : nn::Module {
  nn::Linear<T> fc1, fc2;
  explicit Actor(Generator& g) : fc1({.in = obs_dim, .out = 16}, g), fc2({.in = 16, .out = act_dim}, g) {}
  Var<T> forward(const Var<T>& s) { return tanh(fc2(relu(fc1(s)))); }
  void visit(nn::Visitor<T>& v) {
    v.module("fc1", fc1);
    v.module("fc2", fc2);
  }
};

/// Q(s, a) = out(relu(fs(s) + fa(a))).
template <std::floating_point T>
struct Q : nn::Module {
  nn::Linear<T> fs, fa, out;
  explicit Q(Generator& g)
      : fs({.in = obs_dim, .out = 16}, g), fa({.in = act_dim, .out = 16}, g), out({.in = 16, .out = 1}, g) {}
  Var<T> forward(const Var<T>& s, const Var<T>& a) { return out(relu(fs(s) + fa(a))); }
  void visit(nn::Visitor<T>& v) {
    v.module("fs", fs);
    v.module("fa", fa);
    v.module("out", out);
  }
};

template <std::floating_point T>
struct TwinCritic : nn::Module {
  Q<T> q1, q2;
  explicit TwinCritic(Generator& g) : q1(g), q2(g) {}
  void visit(nn::Visitor<T>& v) {
    v.module("q1", q1);
    v.module("q2", q2);
  }
};

/// A small TD3-shaped training run; `seed` drives initialisation, data and noise.
template <std::floating_point T>
struct Td3Run {
  static constexpr index_t row = obs_dim + act_dim + 1 + obs_dim;  // s, a, r, s'
  Generator init;
  Actor<T> actor;
  TwinCritic<T> critic;
  Actor<T> actor_target;
  TwinCritic<T> critic_target;
  optim::Adam<T> actor_opt;
  optim::AdamW<T> critic_opt;
  optim::StepLR actor_sched;
  Tensor<T> replay = Tensor<T>::zeros({capacity, row});
  Generator data, noise;
  std::int64_t step = 0;

  explicit Td3Run(std::uint64_t seed)
      : init(seed),
        actor(init),
        critic(init),
        actor_target(actor),  // deep copies: independent target networks
        critic_target(critic),
        actor_opt(nn::parameters<T>(actor), {.lr = 3e-3}),
        critic_opt(nn::parameters<T>(critic), {.lr = 2e-3, .weight_decay = 0.01}),
        actor_sched(actor_opt, {.step_size = 5, .gamma = 0.7}),
        data(seed + 1),
        noise(seed + 2) {}

  /// Writes one transition into the ring buffer, then one critic update and, every other
  /// step, an actor update, a scheduler step and the Polyak updates of both targets.
  void train_step() {
    T* slot = replay.data() + (step % capacity) * row;
    for (index_t j = 0; j < row; ++j) slot[j] = static_cast<T>(data.normal());
    const index_t filled = std::min<index_t>(step + 1, capacity);

    Tensor<T> s = Tensor<T>::empty({batch, obs_dim}), a = Tensor<T>::empty({batch, act_dim}),
              r = Tensor<T>::empty({batch, 1}), s2 = Tensor<T>::empty({batch, obs_dim});
    for (index_t i = 0; i < batch; ++i) {
      const T* src = replay.data() + static_cast<index_t>(data() % static_cast<std::uint64_t>(filled)) * row;
      for (index_t j = 0; j < obs_dim; ++j) s.at({i, j}) = src[j];
      for (index_t j = 0; j < act_dim; ++j) a.at({i, j}) = src[obs_dim + j];
      r.at({i, 0}) = src[obs_dim + act_dim];
      for (index_t j = 0; j < obs_dim; ++j) s2.at({i, j}) = src[obs_dim + act_dim + 1 + j];
    }
    Tensor<T> y = Tensor<T>::empty({batch, 1});
    {
      NoGradGuard no_grad;
      Tensor<T> a2 = actor_target.forward(Var<T>(s2)).value().clone();
      for (index_t i = 0; i < a2.numel(); ++i)
        a2[i] = std::clamp<T>(a2[i] + static_cast<T>(std::clamp(noise.normal(0.0, 0.2), -0.5, 0.5)), T(-1), T(1));
      const Tensor<T> t1 = critic_target.q1.forward(Var<T>(s2), Var<T>(a2)).value();
      const Tensor<T> t2 = critic_target.q2.forward(Var<T>(s2), Var<T>(a2)).value();
      for (index_t i = 0; i < batch; ++i) y[i] = r[i] + T(0.9) * std::min(t1[i], t2[i]);
    }
    critic_opt.zero_grad();
    Var<T> critic_loss = mse_loss(critic.q1.forward(Var<T>(s), Var<T>(a)), Var<T>(y)) +
                         mse_loss(critic.q2.forward(Var<T>(s), Var<T>(a)), Var<T>(y));
    critic_loss.backward();
    critic_opt.step();
    if (step % 2 == 1) {
      actor_opt.zero_grad();
      Var<T> actor_loss = -mean(critic.q1.forward(Var<T>(s), actor.forward(Var<T>(s))));
      actor_loss.backward();
      actor_opt.step();
      actor_sched.step(actor_opt);
      optim::polyak_update<T>(actor_target, actor, 0.05);
      optim::polyak_update<T>(critic_target, critic, 0.05);
    }
    ++step;
  }
  void train(std::int64_t n) {
    for (std::int64_t i = 0; i < n; ++i) train_step();
  }

  Checkpoint<T> checkpoint() {
    return {.modules = {{"actor", actor}, {"critic", critic}, {"actor_target", actor_target},
                        {"critic_target", critic_target}},
            .optimizers = {{"actor", &actor_opt}, {"critic", &critic_opt}},
            .schedulers = {{"actor", &actor_sched}},
            .tensors = {{"replay", replay}},
            .generators = {{"data", &data}, {"noise", &noise}},
            .step = step,
            .metadata = {{"replay_filled", std::min<std::int64_t>(step, capacity)}}};
  }
  CheckpointTargets<T> targets() {
    return {.modules = {{"actor", actor}, {"critic", critic}, {"actor_target", actor_target},
                        {"critic_target", critic_target}},
            .optimizers = {{"actor", &actor_opt}, {"critic", &critic_opt}},
            .schedulers = {{"actor", &actor_sched}},
            .tensors = {{"replay", &replay}},
            .generators = {{"data", &data}, {"noise", &noise}}};
  }
};

template <std::floating_point T>
::testing::AssertionResult same_map(const std::map<std::string, Tensor<T>>& a, const std::map<std::string, Tensor<T>>& b,
                                    const char* what) {
  if (a.size() != b.size()) return ::testing::AssertionFailure() << what << ": " << a.size() << " vs " << b.size();
  for (const auto& [name, t] : a) {
    auto it = b.find(name);
    if (it == b.end() || !bitwise_equal(t, it->second))
      return ::testing::AssertionFailure() << what << ": " << name << (it == b.end() ? " missing" : " differs");
  }
  return ::testing::AssertionSuccess();
}

/// Every part of two runs, bitwise.
template <std::floating_point T>
::testing::AssertionResult same_run(Td3Run<T>& a, Td3Run<T>& b) {
  for (auto r : {same_map(nn::state_dict<T>(a.actor), nn::state_dict<T>(b.actor), "actor"),
                 same_map(nn::state_dict<T>(a.critic), nn::state_dict<T>(b.critic), "critic"),
                 same_map(nn::state_dict<T>(a.actor_target), nn::state_dict<T>(b.actor_target), "actor_target"),
                 same_map(nn::state_dict<T>(a.critic_target), nn::state_dict<T>(b.critic_target), "critic_target"),
                 same_map(a.actor_opt.state_dict(), b.actor_opt.state_dict(), "actor optimizer"),
                 same_map(a.critic_opt.state_dict(), b.critic_opt.state_dict(), "critic optimizer"),
                 same_map(a.actor_sched.template state_dict<double>(), b.actor_sched.template state_dict<double>(),
                          "scheduler")})
    if (!r) return r;
  if (!bitwise_equal(a.replay, b.replay)) return ::testing::AssertionFailure() << "replay differs";
  if (!(a.data.snapshot() == b.data.snapshot()) || !(a.noise.snapshot() == b.noise.snapshot()))
    return ::testing::AssertionFailure() << "a generator differs";
  if (a.step != b.step) return ::testing::AssertionFailure() << "step " << a.step << " vs " << b.step;
  return ::testing::AssertionSuccess();
}

template <class T>
class CheckpointManyParts : public ::testing::Test {};
using Scalars = ::testing::Types<float, double>;
TYPED_TEST_SUITE(CheckpointManyParts, Scalars);

TYPED_TEST(CheckpointManyParts, ResumeIsBitwiseTheUninterruptedRun) {
  using T = TypeParam;
  constexpr std::int64_t total = 60, k = 27;  // k odd: the resumed run starts with an actor update
  TempDir dir;
  const auto path = dir / "td3.safetensors";

  Td3Run<T> straight(7);
  straight.train(total);
  {
    Td3Run<T> first(7);
    first.train(k);
    save_checkpoint<T>(path, first.checkpoint());
  }
  const CheckpointInfo info = read_checkpoint_info(path);
  EXPECT_EQ(info.step, k);
  EXPECT_EQ(info.modules, (std::vector<std::string>{"actor", "critic", "actor_target", "critic_target"}));
  EXPECT_EQ(info.optimizers, (std::map<std::string, std::string>{{"actor", "Adam"}, {"critic", "AdamW"}}));
  EXPECT_EQ(info.schedulers, (std::map<std::string, std::string>{{"actor", "StepLR"}}));
  EXPECT_EQ(info.tensors, std::vector<std::string>{"replay"});
  EXPECT_EQ(info.metadata["replay_filled"], capacity);
  EXPECT_FALSE(info.optimizer.has_value());
  const auto file = SafetensorsFile::open(path);
  EXPECT_TRUE(file.contains("module/critic_target/q2.out.weight"));
  EXPECT_TRUE(file.contains("optim/critic/state.0.exp_avg"));
  EXPECT_EQ(file.entry("tensor/replay").shape, (Shape{capacity, Td3Run<T>::row}));
  EXPECT_EQ(file.entry("tensor/replay").dtype, dtype_of<T>);

  Td3Run<T> resumed(99);  // other weights, data and noise
  ASSERT_FALSE(same_run(straight, resumed));
  resumed.step = load_checkpoint<T>(path, resumed.targets()).step;
  resumed.train(total - k);
  EXPECT_TRUE(same_run(straight, resumed));

  // Controls, so that the comparison above can fail: without the replay buffer, or without
  // the critic's optimizer state, the resumed run drifts away.
  Td3Run<T> no_replay(99);
  auto targets = no_replay.targets();
  targets.tensors.clear();
  targets.strict = false;
  no_replay.step = load_checkpoint<T>(path, targets).step;
  no_replay.train(total - k);
  EXPECT_FALSE(same_map(nn::state_dict<T>(straight.actor), nn::state_dict<T>(no_replay.actor), "actor"));

  Td3Run<T> no_critic_opt(99);
  targets = no_critic_opt.targets();
  targets.optimizers.pop_back();
  targets.strict = false;
  no_critic_opt.step = load_checkpoint<T>(path, targets).step;
  no_critic_opt.train(total - k);
  EXPECT_FALSE(same_map(nn::state_dict<T>(straight.critic), nn::state_dict<T>(no_critic_opt.critic), "critic"));
}

class CheckpointNames : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = dir_ / "td3.safetensors";
    Td3Run<float> a(3);
    a.train(9);
    save_checkpoint<float>(path_, a.checkpoint());
  }
  /// A fresh run to load into, and a twin of it for the "unchanged" checks.
  Td3Run<float>& target() {
    target_ = std::make_unique<Td3Run<float>>(50);
    target_->train(3);
    before_ = std::make_unique<Td3Run<float>>(50);
    before_->train(3);
    return *target_;
  }
  ::testing::AssertionResult unchanged() { return same_run(*before_, *target_); }

  TempDir dir_;
  std::filesystem::path path_;
  std::unique_ptr<Td3Run<float>> target_, before_;
};

TEST_F(CheckpointNames, NamesGivenButNotStoredAndStoredButNotGivenAreListed) {
  Td3Run<float>& t = target();
  auto targets = t.targets();
  targets.modules[1].first = "critic2";    // given, not stored; and "critic" stored, not given
  targets.optimizers.pop_back();           // "critic" optimizer stored, not given
  targets.tensors[0].first = "buffer";     // given, not stored
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { load_checkpoint<float>(path_, targets); },
      {"load_checkpoint()", path_.string(), "does not match the targets",
       "module 'critic2' was given but the checkpoint holds no module of that name (it holds: 'actor', 'critic', "
       "'actor_target', 'critic_target')",
       "the checkpoint holds module 'critic' but no target of that name was given",
       "the checkpoint holds optimizer 'critic' (AdamW) but no target", "tensor 'buffer' was given",
       "the checkpoint holds tensor 'replay' but no target"}));
  EXPECT_TRUE(unchanged());

  // Non-strict skips what has no target, but a target without its part is still an error.
  targets.strict = false;
  EXPECT_TRUE(throws_with<ValueError>([&] { load_checkpoint<float>(path_, targets); },
                                      {"module 'critic2' was given", "tensor 'buffer' was given"}));
  EXPECT_TRUE(unchanged());

  // Another optimizer kind under the right name.
  targets = t.targets();
  optim::SGD<float> sgd(nn::parameters<float>(t.critic));
  targets.optimizers[1].second = &sgd;
  EXPECT_TRUE(throws_with<ValueError>([&] { load_checkpoint<float>(path_, targets); },
                                      {"optimizer 'critic': the checkpoint holds optimizer state of AdamW, the target is SGD"}));
  EXPECT_TRUE(unchanged());
}

TEST_F(CheckpointNames, APartThatRefusesRollsBackTheOthers) {
  Td3Run<float>& t = target();
  // The critic's optimizer over one parameter only: the modules and the actor's optimizer
  // load first, then it refuses, and all of them must be put back.
  optim::AdamW<float> partial({t.critic.q1.fs.weight().var()});
  auto targets = t.targets();
  targets.optimizers[1].second = &partial;
  EXPECT_TRUE(throws_with<ValueError>([&] { load_checkpoint<float>(path_, targets); },
                                      {path_.string(), "optimizer 'critic' state does not fit"}));
  EXPECT_TRUE(unchanged());

  // A critic target of another structure: refused by the module load, nothing changes.
  Generator g(1);
  Actor<float> wrong(g);
  targets = t.targets();
  targets.modules[3].second = wrong;
  const auto wrong_before = nn::state_dict<float>(wrong);
  EXPECT_TRUE(throws_with<ValueError>([&] { load_checkpoint<float>(path_, targets); },
                                      {"module 'critic_target' state does not fit", "missing keys"}));
  EXPECT_TRUE(unchanged());
  EXPECT_TRUE(same_map(wrong_before, nn::state_dict<float>(wrong), "wrong"));

  // And the same targets, right this time, load.
  t.step = load_checkpoint<float>(path_, t.targets()).step;
  EXPECT_EQ(t.step, 9);
}

TEST_F(CheckpointNames, OneModelShorthandsAreThePartsModelOptimizerScheduler) {
  Td3Run<float>& t = target();
  const auto path = dir_ / "one.safetensors";
  save_checkpoint<float>(path, {.module = t.actor, .optimizer = &t.actor_opt, .scheduler = &t.actor_sched, .step = 3});
  Td3Run<float> other(77);
  load_checkpoint<float>(path, {.modules = {{"model", other.actor}},
                                .optimizers = {{"optimizer", &other.actor_opt}},
                                .schedulers = {{"scheduler", &other.actor_sched}}});
  EXPECT_TRUE(same_map(nn::state_dict<float>(t.actor), nn::state_dict<float>(other.actor), "actor"));
  EXPECT_TRUE(same_map(t.actor_opt.state_dict(), other.actor_opt.state_dict(), "optimizer"));
  const CheckpointInfo info = read_checkpoint_info(path);
  EXPECT_EQ(info.optimizer, "Adam");
  EXPECT_EQ(info.scheduler, "StepLR");

  // A shorthand and a named part of the same name collide.
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { save_checkpoint<float>(dir_ / "x.safetensors", {.module = t.actor, .modules = {{"model", t.critic}}}); },
      {"module name 'model' appears twice", ".module is the module 'model'"}));
  EXPECT_FALSE(std::filesystem::exists(dir_ / "x.safetensors"));
}

TEST_F(CheckpointNames, BadNamesAndUndefinedTensorsThrowBeforeWriting) {
  Td3Run<float>& t = target();
  const auto p = dir_ / "never.safetensors";
  EXPECT_TRUE(throws_with<ValueError>([&] { save_checkpoint<float>(p, {.modules = {{"a/b", t.actor}}}); },
                                      {"module name 'a/b' must be non-empty and contain no '/'"}));
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { save_checkpoint<float>(p, {.modules = {{"a", t.actor}, {"a", t.actor_target}}}); },
      {"module name 'a' appears twice"}));
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { save_checkpoint<float>(p, {.modules = {{"a", t.actor}}, .optimizers = {{"a", nullptr}}}); },
      {"optimizer 'a' is null"}));
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { save_checkpoint<float>(p, {.modules = {{"a", t.actor}}, .tensors = {{"buf", Tensor<float>()}}}); },
      {"tensor 'buf' is null"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { save_checkpoint<float>(p, {.tensors = {{"buf", t.replay}}}); },
                                      {"a module is required"}));
  EXPECT_FALSE(std::filesystem::exists(p));
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec::io
