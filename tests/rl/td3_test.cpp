// tests/rl/td3_test.cpp: rl::TD3 on small MLPs: the presets' values, bad hyperparameters and
// batches, the update order of sfujim/TD3 (the actor loss is -mean Q1 of the critic *after*
// its step, with the actor *before* its step; TD3+BC's loss likewise), delayed actor and
// target updates with exact Polyak averages, 1 - terminated in the target, and a bitwise
// resume from a checkpoint.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <vector>

#include "fec/rl/replay_buffer.hpp"
#include "fec/rl/td3.hpp"
#include "pendulum_td3.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::Tensor;
using fec::Var;
using fec::examples::PendulumActor;
using fec::examples::PendulumCritic;
using Agent = fec::rl::TD3<PendulumActor, PendulumCritic, float>;

Agent make_agent(std::uint64_t seed, fec::rl::TD3Options o) {
  fec::Generator gen(seed);
  PendulumActor a(3, 1, 16, o.max_action, gen);
  PendulumCritic c1(3, 1, 16, gen), c2(3, 1, 16, gen);
  return Agent(std::move(a), std::move(c1), std::move(c2), o);
}

fec::rl::TD3Batch<float> random_batch(fec::index_t n, fec::Generator& gen, float terminated = 0) {
  fec::rl::TD3Batch<float> b{fec::randn<float>({n, 3}, gen), fec::rand_uniform<float>({n, 1}, gen, -1.f, 1.f),
                             fec::randn<float>({n, 1}, gen), fec::randn<float>({n, 3}, gen),
                             Tensor<float>::full({n, 1}, terminated)};
  return b;
}

std::vector<std::vector<float>> values(const auto& module) {
  std::vector<std::vector<float>> out;
  for (const auto& p : fec::nn::parameters<float>(module)) out.push_back(p.value().to_vector());
  return out;
}

TEST(TD3, PresetsHoldThePapersValues) {
  const auto d = fec::rl::td3_defaults();
  EXPECT_EQ(d.batch_size, 256);
  EXPECT_EQ(d.gamma, 0.99);
  EXPECT_EQ(d.tau, 0.005);
  EXPECT_EQ(d.policy_delay, 2);
  EXPECT_EQ(d.actor_lr, 3e-4);
  EXPECT_EQ(d.policy_noise, 0.2);
  EXPECT_EQ(d.noise_clip, 0.5);
  EXPECT_EQ(d.exploration_noise, 0.1);
  EXPECT_EQ(d.start_steps, 25000);
  const auto f = fec::rl::fec_finetune();
  EXPECT_EQ(f.batch_size, 256);
  EXPECT_EQ(f.gamma, 0.99);
  EXPECT_EQ(f.tau, 0.005);
  EXPECT_EQ(f.policy_delay, 2);
  EXPECT_EQ(f.actor_lr, 5e-5);
  EXPECT_EQ(f.critic_lr, 5e-5);
  EXPECT_EQ(f.policy_noise, 0.05);
  EXPECT_EQ(f.noise_clip, 0.08);
  EXPECT_EQ(f.optimizer, fec::rl::TD3Optimizer::adamw);
  EXPECT_EQ(f.weight_decay, 1e-5);
  EXPECT_EQ(f.grad_clip_norm, 5.0);
  Agent agent = make_agent(0, f);
  EXPECT_EQ(agent.critic_optimizer().name(), "AdamW");
  EXPECT_EQ(agent.critic_optimizer().weight_decay(), 1e-5f);
}

TEST(TD3, BadHyperparametersAndBatchesAreRefused) {
  using fec::testing::throws_with;
  auto with = [](auto edit) {
    fec::rl::TD3Options o;
    edit(o);
    return o;
  };
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { make_agent(0, with([](auto& o) { o.tau = 0; })); },
                                           {"TD3::TD3()", "tau must be in (0, 1]", "got 0"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { make_agent(0, with([](auto& o) { o.tau = 1.5; })); },
                                           {"TD3::TD3()", "tau", "1.5"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { make_agent(0, with([](auto& o) { o.policy_delay = 0; })); },
                                           {"TD3::TD3()", "policy_delay must be >= 1", "got 0"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { make_agent(0, with([](auto& o) { o.gamma = 1.2; })); },
                                           {"gamma", "1.2"}));
  Agent agent = make_agent(0, {});
  fec::Generator gen(1);
  auto b = random_batch(8, gen);
  b.reward.at({3, 0}) = std::nanf("");
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { agent.update(b, gen); }, {"TD3::update()", "reward 3", "nan"}));
  b = random_batch(8, gen);
  b.reward = Tensor<float>::zeros({8});
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { agent.update(b, gen); }, {"TD3::update()", "[8, 1]", "[8]"}));
  b = random_batch(8, gen);
  b.obs = Tensor<float>::zeros({8, 4});
  b.next_obs = Tensor<float>::zeros({8, 4});
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { agent.update(b, gen); }, {"Linear::forward()", "4"}));
  b = random_batch(8, gen);
  b.terminated.at({0, 0}) = 0.5f;
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { agent.update(b, gen); }, {"terminated 0", "0 or 1", "0.5"}));
  EXPECT_EQ(agent.step(), 0);  // refused batches change nothing
}

TEST(TD3, TerminatedStopsBootstrapping) {
  fec::Generator gen(2);
  for (float term : {0.f, 1.f}) {
    Agent agent = make_agent(3, {.gamma = 0.9});
    fec::Generator g(4);
    const auto b = random_batch(32, g, term);
    const auto stats = agent.update(b, gen);
    const double r = fec::mean(b.reward);
    if (term == 1.f) {
      EXPECT_NEAR(stats.target_mean, r, 1e-6);  // y = r exactly where terminated
    } else {
      EXPECT_GT(std::abs(stats.target_mean - r), 1e-4);  // bootstrapped
    }
  }
}

/// The actor loss update() reports, recomputed from the actor before and the critic after.
double expected_actor_loss(Agent& agent, const fec::rl::TD3Batch<float>& b, const Tensor<float>& pi_before,
                           bool bc) {
  fec::NoGradGuard no_grad;
  const Tensor<float> q = agent.critic1().forward(Var<float>(b.obs), Var<float>(pi_before)).value();
  double mq = fec::mean(q), mabs = fec::mean(fec::abs(q));
  if (!bc) return -mq;
  double mse = 0;
  for (fec::index_t i = 0; i < b.action.numel(); ++i) mse += (pi_before[i] - b.action[i]) * (pi_before[i] - b.action[i]);
  mse /= static_cast<double>(b.action.numel());
  return mse - 2.5 / mabs * mq;
}

TEST(TD3, DelayedActorUpdatesInSfujimsOrderWithExactPolyakTargets) {
  for (bool bc : {false, true}) {
    Agent agent = make_agent(5, {.tau = 0.25, .policy_delay = 3, .td3_bc = bc});
    fec::Generator gen(6), data(7);
    const auto actor0 = values(agent.actor()), target0 = values(agent.actor_target());
    EXPECT_EQ(actor0, target0);  // the target starts as a copy
    for (int it = 1; it <= 6; ++it) {
      const auto b = random_batch(16, data);
      const auto actor_before = values(agent.actor()), target_before = values(agent.actor_target());
      const auto c1_target_before = values(agent.critic1_target());
      const Tensor<float> pi_before = agent.act(b.obs);
      const auto stats = agent.update(b, gen);
      EXPECT_EQ(agent.step(), it);
      const bool actor_step = it % 3 == 0;
      EXPECT_EQ(stats.actor_updated, actor_step) << "update " << it;
      EXPECT_TRUE(std::isfinite(stats.critic_loss));
      if (!actor_step) {
        EXPECT_TRUE(std::isnan(stats.actor_loss));
        EXPECT_EQ(values(agent.actor()), actor_before);
        EXPECT_EQ(values(agent.actor_target()), target_before);
        EXPECT_EQ(values(agent.critic1_target()), c1_target_before);
        continue;
      }
      EXPECT_NE(values(agent.actor()), actor_before);
      EXPECT_NEAR(stats.actor_loss, expected_actor_loss(agent, b, pi_before, bc), 1e-5 * (1 + std::abs(stats.actor_loss)))
          << (bc ? "TD3+BC" : "TD3") << " update " << it;
      // target' = target * (1 - tau) + tau * actor (after the actor step), in float, bitwise
      const auto actor_after = values(agent.actor()), target_after = values(agent.actor_target());
      for (std::size_t p = 0; p < actor_after.size(); ++p)
        for (std::size_t i = 0; i < actor_after[p].size(); ++i)
          ASSERT_EQ(target_after[p][i], target_before[p][i] * 0.75f + 0.25f * actor_after[p][i]);
      const auto c1_after = values(agent.critic1()), c1_target_after = values(agent.critic1_target());
      for (std::size_t p = 0; p < c1_after.size(); ++p)
        for (std::size_t i = 0; i < c1_after[p].size(); ++i)
          ASSERT_EQ(c1_target_after[p][i], c1_target_before[p][i] * 0.75f + 0.25f * c1_after[p][i]);
    }
  }
}

TEST(TD3, ResumesBitwiseFromACheckpoint) {
  const fec::rl::TD3Options o{.optimizer = fec::rl::TD3Optimizer::adamw, .weight_decay = 1e-5, .grad_clip_norm = 5};
  const auto path = std::filesystem::temp_directory_path() / "fec_td3_resume.safetensors";
  fec::rl::ReplayBuffer<float> replay(64, {{"obs", {3}}, {"action", {1}}, {"reward", {1}}, {"next_obs", {3}},
                                           {"terminated", {1}}});
  fec::Generator fill(8);
  for (int k = 0; k < 64; ++k) {
    const auto b = random_batch(1, fill, float(k % 7 == 0));
    replay.add({b.obs.span(), b.action.span(), b.reward.span(), b.next_obs.span(), b.terminated.span()});
  }
  auto run = [&](Agent& agent, fec::Generator& sample, fec::Generator& noise, int n) {
    std::vector<double> losses;
    std::vector<Tensor<float>> batch = replay.make_batch(16);
    for (int i = 0; i < n; ++i) {
      replay.sample(sample, batch);
      const auto s = agent.update({batch[0], batch[1], batch[2], batch[3], batch[4]}, noise);
      losses.push_back(s.critic_loss);
      losses.push_back(s.actor_loss);
    }
    return losses;
  };
  Agent a = make_agent(9, o);
  fec::Generator sample_a(10), noise_a(11);
  run(a, sample_a, noise_a, 7);
  a.save(path, {{"sample", &sample_a}, {"noise", &noise_a}});
  const auto continued = run(a, sample_a, noise_a, 9);

  Agent b = make_agent(99, o);  // other initial weights, all overwritten by the load
  fec::Generator sample_b(0), noise_b(0);
  b.load(path, {{"sample", &sample_b}, {"noise", &noise_b}});
  EXPECT_EQ(b.step(), 7);
  const auto resumed = run(b, sample_b, noise_b, 9);
  ASSERT_EQ(continued.size(), resumed.size());
  for (std::size_t i = 0; i < continued.size(); ++i)
    if (!std::isnan(continued[i])) {
      EXPECT_EQ(continued[i], resumed[i]) << "entry " << i;
    }
  EXPECT_EQ(values(a.actor()), values(b.actor()));
  EXPECT_EQ(values(a.critic2_target()), values(b.critic2_target()));
  const auto info = fec::io::read_checkpoint_info(path);
  EXPECT_EQ(info.modules.size(), 6u);
  EXPECT_EQ(info.optimizers.at("critic"), "AdamW");
  std::filesystem::remove(path);
}

// Q(s, a) = sum_i a_i^2: the target y = gamma * min(Q1', Q2') shows how far the smoothed
// target actions reach. With noise far above every bound, each a'_i lands on +-its own bound.
class SumCritic : public fec::nn::Module {
 public:
  SumCritic() : lin_({.in = 1, .out = 1}, gen_) {
    lin_.weight().mutable_value().fill_(1.0f);
    lin_.bias().mutable_value().fill_(0.0f);
  }
  Var<float> forward(const Var<float>&, const Var<float>& a) const { return lin_(fec::sum(a * a, {1}, true)); }
  void visit(fec::nn::Visitor<float>& v) { v.module("lin", lin_); }

 private:
  fec::Generator gen_{0};
  fec::nn::Linear<float> lin_;
};

TEST(TD3, PerDimensionActionBoundsClipTheTargetActions) {
  using SumAgent = fec::rl::TD3<PendulumActor, SumCritic, float>;
  fec::rl::TD3Options o = fec::rl::td3_defaults();
  o.policy_noise = 1000.0;
  o.noise_clip = 1000.0;
  o.max_action = 5.0;
  o.gamma = 1.0;
  o.action_bounds = {0.1, 2.0};
  fec::Generator gen(0);
  SumAgent agent(PendulumActor(3, 2, 8, 0.05, gen), SumCritic(), SumCritic(), o);
  fec::rl::TD3Batch<float> b{fec::randn<float>({512, 3}, gen), Tensor<float>::zeros({512, 2}), Tensor<float>::zeros({512, 1}),
                             fec::randn<float>({512, 3}, gen), Tensor<float>::zeros({512, 1})};
  const auto s = agent.update(b, gen);
  // Every row: y = 0.1^2 + 2.0^2 (one bound per dimension); with max_action alone it would be 50.
  EXPECT_NEAR(s.target_mean, 0.01 + 4.0, 1e-5);
  o.action_bounds = {};
  SumAgent scalar(PendulumActor(3, 2, 8, 0.05, gen), SumCritic(), SumCritic(), o);
  EXPECT_NEAR(scalar.update(b, gen).target_mean, 50.0, 1e-4);
  // The constructor and update() refuse bounds that do not fit.
  o.action_bounds = {0.1, -1.0};
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>(
      [&] { SumAgent(PendulumActor(3, 2, 8, 0.05, gen), SumCritic(), SumCritic(), o); }, {"action_bounds[1]", "-1"}));
  o.action_bounds = {0.1, 2.0, 1.0};
  SumAgent three(PendulumActor(3, 2, 8, 0.05, gen), SumCritic(), SumCritic(), o);
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>([&] { three.update(b, gen); },
                                                         {"3 action_bounds for actions of 2 dimensions"}));
  EXPECT_EQ(three.step(), 0);
}

TEST(TD3, CriticWarmupHoldsTheActorButNotTheCriticTargets) {
  auto o = fec::rl::td3_defaults();
  o.critic_warmup = 4;
  Agent agent = make_agent(5, o);
  fec::Generator gen(9);
  const auto actor0 = values(agent.actor());
  const auto target0 = values(agent.critic1_target());
  for (int i = 1; i <= 4; ++i) EXPECT_FALSE(agent.update(random_batch(32, gen), gen).actor_updated) << "update " << i;
  EXPECT_EQ(values(agent.actor()), actor0);
  EXPECT_NE(values(agent.critic1_target()), target0);
  EXPECT_FALSE(agent.update(random_batch(32, gen), gen).actor_updated);  // 5: not a delay multiple
  EXPECT_TRUE(agent.update(random_batch(32, gen), gen).actor_updated);   // 6
  EXPECT_NE(values(agent.actor()), actor0);
  o.critic_warmup = -1;
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([&] { make_agent(5, o); }, {"critic_warmup must be >= 0, got -1"}));
}

TEST(TD3, ANonFiniteLossThrowsOrIsSkippedAndChangesNothing) {
  auto o = fec::rl::td3_defaults();
  fec::Generator gen(3);
  auto bad = random_batch(16, gen);
  bad.obs.at({4, 1}) = std::nanf("");  // a NaN observation poisons Q and the critic loss
  Agent agent = make_agent(5, o);
  const auto before = values(agent.critic1());
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([&] { agent.update(bad, gen); },
                                                         {"TD3::update(): update 1", "the critic loss is nan"}));
  EXPECT_EQ(agent.step(), 0);
  EXPECT_EQ(values(agent.critic1()), before);
  o.skip_non_finite = true;
  Agent skipping = make_agent(5, o);
  const auto s = skipping.update(bad, gen);
  EXPECT_TRUE(s.skipped);
  EXPECT_EQ(skipping.skipped_updates(), 1);
  EXPECT_EQ(skipping.step(), 0);
  EXPECT_EQ(values(skipping.critic1()), before);
  // A good batch then updates as usual.
  EXPECT_FALSE(skipping.update(random_batch(16, gen), gen).skipped);
  EXPECT_EQ(skipping.step(), 1);
  EXPECT_NE(values(skipping.critic1()), before);
}

}  // namespace FEC_TEST_UNIT
