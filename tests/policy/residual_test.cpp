// tests/policy/residual_test.cpp: policy::ResidualActor / ResidualCritic: delta = 0 before
// training (the action is the clipped BC action), the per-dim delta limits, the gripper sign
// rule, act_into() against forward(), a TD3<ResidualActor, ResidualCritic> update with
// rl::fec_finetune() that moves delta off zero, and bad sizes refused with the sizes named.
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <span>
#include <vector>

#include "fec/policy/residual.hpp"
#include "fec/rl/td3.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::index_t;
using fec::Tensor;
using fec::Var;
using fec::policy::ResidualActor;
using fec::policy::ResidualActorOptions;
using fec::policy::ResidualCritic;
using fec::policy::ResidualCriticOptions;

// Small networks for speed where the size does not matter.
ResidualActorOptions small_actor() { return {.feature_dim = 8, .cond_dim = 6, .hidden = {32, 32, 16}}; }
ResidualCriticOptions small_critic() { return {.feature_dim = 8, .cond_dim = 6, .hidden = {32, 32, 16}}; }

static_assert(fec::rl::ActorModule<ResidualActor<float>, float>);
static_assert(fec::rl::CriticModule<ResidualCritic<float>, float>);

TEST(ResidualActor, DeltaIsZeroBeforeTrainingAndTheActionIsTheClippedBase) {
  fec::Generator gen(1);
  ResidualActor<float> actor({}, gen);  // the paper's sizes: 256 + 256 + 7 -> 512-512-256 -> 7
  EXPECT_EQ(actor.obs_dim(), 519);
  for (index_t i = 0; i < actor.out().weight().value().numel(); ++i) ASSERT_EQ(actor.out().weight().value()[i], 0.f);
  const index_t n = 5;
  const Tensor<float> features = fec::randn<float>({n, 256}, gen), g = fec::randn<float>({n, 256}, gen);
  Tensor<float> base = fec::rand_uniform<float>({n, 7}, gen, -1.5f, 1.5f);  // some arm entries outside [-1, 1]
  const Tensor<float> delta = actor.forward(Var<float>(fec::policy::residual_obs(features, g, base))).value();
  ASSERT_EQ(delta.shape(), (fec::Shape{n, 7}));
  for (index_t i = 0; i < delta.numel(); ++i) EXPECT_EQ(delta[i], 0.f);
  const Tensor<float> action = fec::policy::compose_action(base, delta);
  for (index_t r = 0; r < n; ++r) {
    for (index_t j = 0; j < 6; ++j) EXPECT_EQ(action[r * 7 + j], std::clamp(base[r * 7 + j], -1.f, 1.f));
    EXPECT_EQ(action[r * 7 + 6], base[r * 7 + 6] >= 0 ? 1.f : -1.f);
  }
}

TEST(ResidualActor, DeltaLimitsHoldForHugePreActivations) {
  fec::Generator gen(2);
  ResidualActor<float> actor(small_actor(), gen);
  // Output weights of +-1e4: the pre-activations are in the thousands; tanh saturates.
  Tensor<float>& w = actor.out().weight().mutable_value();
  for (index_t i = 0; i < w.numel(); ++i) w[i] = (i % 3 == 0 ? -1e4f : 1e4f);
  const Tensor<float> obs = fec::randn<float>({64, actor.obs_dim()}, gen);
  const Tensor<float> delta = actor.forward(Var<float>(obs)).value();
  const std::vector<double> scale = fec::policy::default_delta_scale();
  bool reached = false;
  for (index_t r = 0; r < 64; ++r)
    for (index_t j = 0; j < 7; ++j) {
      const float d = delta[r * 7 + j];
      ASSERT_TRUE(std::isfinite(d));
      EXPECT_LE(std::abs(d), static_cast<float>(scale[j]));
      reached = reached || std::abs(d) == static_cast<float>(scale[j]);
    }
  EXPECT_TRUE(reached);  // saturation reaches the limit itself
}

TEST(ResidualActor, CustomDeltaScale) {
  fec::Generator gen(3);
  ResidualActorOptions o = small_actor();
  o.delta_scale = {0.5, 0.25, 0.1, 0.1, 0.1, 0.1, 1.0};
  ResidualActor<float> actor(o, gen);
  actor.out().bias().mutable_value().fill_(100.f);  // tanh = 1 for every sample
  const Tensor<float> delta = actor.forward(Var<float>(fec::randn<float>({2, actor.obs_dim()}, gen))).value();
  for (index_t j = 0; j < 7; ++j) EXPECT_FLOAT_EQ(delta[7 + j], static_cast<float>(o.delta_scale[j]));
}

TEST(ComposeAction, GripperSignRuleAndArmClip) {
  const std::vector<float> base{0.95f, -0.95f, 0.f, 0.5f, -1.f, 1.f, 1.f};
  std::vector<float> out(7);
  // The gripper flips when delta_g outweighs the base; sign(0) is +1 (open).
  const std::vector<float> d1{0.1f, -0.1f, 0.05f, -0.05f, 0.1f, -0.1f, -1.5f};
  fec::policy::compose_action_into<float>(base, d1, out);
  const std::vector<float> want1{1.f, -1.f, 0.05f, 0.45f, -0.9f, 0.9f, -1.f};
  for (int j = 0; j < 7; ++j) EXPECT_FLOAT_EQ(out[j], want1[j]) << j;
  const std::vector<float> d2{0, 0, 0, 0, 0, 0, -0.5f};
  fec::policy::compose_action_into<float>(base, d2, out);
  EXPECT_EQ(out[6], 1.f);  // 1 - 0.5 > 0
  const std::vector<float> d3{0, 0, 0, 0, 0, 0, -1.f};
  fec::policy::compose_action_into<float>(base, d3, out);
  EXPECT_EQ(out[6], 1.f);  // 1 - 1 = 0 -> +1
  const std::vector<float> closed{0, 0, 0, 0, 0, 0, -1.f}, d4{0, 0, 0, 0, 0, 0, 1.5f};
  fec::policy::compose_action_into<float>(closed, d4, out);
  EXPECT_EQ(out[6], 1.f);  // -1 + 1.5 > 0: opens
  EXPECT_EQ(fec::policy::gripper_sign(-1e-7f), -1.f);
}

TEST(ComposeAction, RefusesBadInputAndLeavesOutAlone) {
  using fec::testing::throws_with;
  const std::vector<float> base(7, 0.f), six(6, 0.f);
  std::vector<float> out(7, 42.f);
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::policy::compose_action_into<float>(base, six, out); },
                                           {"compose_action_into()", "7, 6 and 7"}));
  std::vector<float> nan(7, 0.f);
  nan[3] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::policy::compose_action_into<float>(base, nan, out); },
                                           {"entry 3", "not finite"}));
  for (float v : out) EXPECT_EQ(v, 42.f);
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { (void)fec::policy::compose_action(Tensor<float>::zeros({2, 7}), Tensor<float>::zeros({2, 6})); },
      {"compose_action()", "[2, 7]", "[2, 6]"}));
}

TEST(ResidualActor, ActIntoMatchesForward) {
  fec::Generator gen(4);
  ResidualActor<float> actor({}, gen);
  // Move the output layer off zero so the comparison sees a real delta.
  Tensor<float>& w = actor.out().weight().mutable_value();
  for (index_t i = 0; i < w.numel(); ++i) w[i] = static_cast<float>(gen.normal() * 0.2);
  const Tensor<float> f = fec::randn<float>({1, 256}, gen), g = fec::randn<float>({1, 256}, gen);
  const Tensor<float> base = fec::rand_uniform<float>({1, 7}, gen, -1.f, 1.f);
  Tensor<float> delta_ref;
  {
    fec::NoGradGuard no_grad;
    delta_ref = actor.forward(Var<float>(fec::policy::residual_obs(f, g, base))).value();
  }
  const Tensor<float> action_ref = fec::policy::compose_action(base, delta_ref);
  std::vector<float> action(7), delta(7);
  actor.act_into(std::span<const float>(f.data(), 256), std::span<const float>(g.data(), 256),
                 std::span<const float>(base.data(), 7), action, delta);
  bool nonzero = false;
  for (int j = 0; j < 7; ++j) {
    EXPECT_NEAR(delta[j], delta_ref[j], 1e-5f) << j;
    nonzero = nonzero || delta_ref[j] != 0.f;
    if (j < 6) {
      EXPECT_NEAR(action[j], action_ref[j], 1e-5f) << j;
    }
  }
  EXPECT_TRUE(nonzero);
  EXPECT_EQ(action[6], action_ref[6]);
  // A copy (a TD3 target) has its own workspace and the same numbers.
  ResidualActor<float> copy = actor;
  std::vector<float> action2(7);
  copy.act_into(std::span<const float>(f.data(), 256), std::span<const float>(g.data(), 256),
                std::span<const float>(base.data(), 7), action2);
  EXPECT_EQ(action2, action);
}

/// act_into's delta for one random step, and forward()'s.
struct StepPair {
  std::vector<float> act, ref;
};
StepPair step_pair(ResidualActor<float>& actor, fec::Generator& gen) {
  const Tensor<float> f = fec::randn<float>({1, 256}, gen), g = fec::randn<float>({1, 256}, gen);
  const Tensor<float> base = fec::rand_uniform<float>({1, 7}, gen, -1.f, 1.f);
  StepPair p{std::vector<float>(7), {}};
  std::vector<float> action(7);
  actor.act_into(std::span<const float>(f.data(), 256), std::span<const float>(g.data(), 256),
                 std::span<const float>(base.data(), 7), action, p.act);
  fec::NoGradGuard no_grad;
  p.ref = actor.forward(Var<float>(fec::policy::residual_obs(f, g, base))).value().to_vector();
  return p;
}

TEST(ResidualActor, NoFutureBaseHasNoGAndActIntoMatchesForward) {
  // BC+RL on a NoFuture BC policy: obs = [features, base action], g empty.
  fec::Generator gen(9);
  ResidualActor<float> actor({.feature_dim = 8, .cond_dim = 0, .hidden = {16}}, gen);
  ResidualCritic<float> critic({.feature_dim = 8, .cond_dim = 0, .hidden = {16}}, gen);
  EXPECT_EQ(actor.obs_dim(), 8 + 7);
  Tensor<float>& w = actor.out().weight().mutable_value();
  for (index_t i = 0; i < w.numel(); ++i) w[i] = static_cast<float>(gen.normal() * 0.2);
  const Tensor<float> f = fec::randn<float>({1, 8}, gen), base = fec::rand_uniform<float>({1, 7}, gen, -1.f, 1.f);
  const Tensor<float> obs = fec::concat<float>({Var<float>(f), Var<float>(base)}, 1).value();
  Tensor<float> delta_ref;
  {
    fec::NoGradGuard no_grad;
    delta_ref = actor.forward(Var<float>(obs)).value();
    EXPECT_EQ(critic.forward(Var<float>(obs), Var<float>(delta_ref)).value().shape(), fec::Shape({1, 1}));
  }
  std::vector<float> action(7), delta(7);
  actor.act_into(std::span<const float>(f.data(), 8), std::span<const float>(), std::span<const float>(base.data(), 7),
                 action, delta);
  bool nonzero = false;
  for (int j = 0; j < 7; ++j) {
    EXPECT_NEAR(delta[j], delta_ref[j], 1e-5f) << j;
    nonzero = nonzero || delta_ref[j] != 0.f;
  }
  EXPECT_TRUE(nonzero);
  std::vector<float> g1(1);
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>(
      [&] { actor.act_into(std::span<const float>(f.data(), 8), g1, std::span<const float>(base.data(), 7), action); },
      {"g 0", "got 8, 1"}));
}

TEST(ResidualActor, ActIntoF16IsCloseAndFollowsWeightChanges) {
  fec::Generator gen(8);
  ResidualActorOptions o;
  o.act_precision = fec::policy::ActPrecision::f16;
  ResidualActor<float> actor(o, gen);
  Tensor<float>& w = actor.out().weight().mutable_value();
  for (index_t i = 0; i < w.numel(); ++i) w[i] = static_cast<float>(gen.normal() * 0.2);
  double worst = 0;
  for (int trial = 0; trial < 10; ++trial) {
    const StepPair p = step_pair(actor, gen);
    for (int j = 0; j < 7; ++j) worst = std::max(worst, std::abs(double(p.act[j]) - p.ref[j]) / (j < 6 ? 0.1 : 2.0));
  }
  // binary16 weights (11 significant bits) through four layers: measured about 1e-3 of the limit.
  EXPECT_LT(worst, 1e-2);
  EXPECT_GT(worst, 0.0);  // the rounding is there: this is not the f32 path
  std::printf("act_into f16 vs forward(): largest |delta difference| / delta_scale = %.3g over 10 steps\n", worst);
  // A weight written in place (as an optimizer step does) is re-encoded before the next step:
  // with the output weights negated, delta changes sign.
  Tensor<float>& w2 = actor.out().weight().mutable_value();
  for (index_t i = 0; i < w2.numel(); ++i) w2[i] = -w2[i];
  fec::Generator same(99), same2(99);
  const StepPair a = step_pair(actor, same);
  for (index_t i = 0; i < w2.numel(); ++i) w2[i] = -w2[i];
  actor.out().weight().mutable_value();  // bump the version: the write above went through data()
  const StepPair b = step_pair(actor, same2);
  for (int j = 0; j < 6; ++j) EXPECT_NEAR(a.act[j], -b.act[j], 1e-6f) << j;
  for (int j = 0; j < 7; ++j) EXPECT_NEAR(a.act[j], a.ref[j], 0.01 * (j < 6 ? 0.1 : 2.0)) << j;
  // A copy encodes its own weights.
  ResidualActor<float> copy = actor;
  fec::Generator g1(5), g2(5);
  const StepPair c = step_pair(copy, g1), d = step_pair(actor, g2);
  EXPECT_EQ(c.act, d.act);
}

TEST(ResidualActor, FastF16DecodeIsExactForEveryBitPattern) {
  // The fallback kernel's decoder against io's reference decoder on all 65,536 patterns.
  for (std::uint32_t h = 0; h < 65536; ++h) {
    const float fast = fec::policy::detail::f16_to_float_fast(static_cast<std::uint16_t>(h));
    const float ref = fec::io::f16_to_float(static_cast<std::uint16_t>(h));
    if (std::isnan(ref)) {
      ASSERT_TRUE(std::isnan(fast)) << h;
    } else {
      ASSERT_EQ(std::bit_cast<std::uint32_t>(fast), std::bit_cast<std::uint32_t>(ref)) << h;
    }
  }
}

TEST(ResidualActor, BadSizesThrowNamingTheSizes) {
  using fec::testing::throws_with;
  fec::Generator gen(5);
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { ResidualActor<float>({.action_dim = 5}, gen); },
                                           {"ResidualActor()", "delta_scale", "action_dim = 5", "got 7"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { ResidualActor<float>({.feature_dim = 0}, gen); },
                                           {"feature_dim must be >= 1, got 0"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { ResidualActor<float>({.hidden = {512, -3}}, gen); },
                                           {"hidden[1]", "got -3"}));
  ResidualActorOptions neg = small_actor();
  neg.delta_scale[6] = -2.0;
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { ResidualActor<float>(neg, gen); }, {"delta_scale[6]", "-2"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { ResidualCritic<float>({.cond_dim = -1}, gen); },
                                           {"ResidualCritic()", "cond_dim must be >= 0", "got -1"}));

  ResidualActor<float> actor(small_actor(), gen);  // obs 8 + 6 + 7 = 21
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { (void)actor.forward(Var<float>(Tensor<float>::zeros({2, 20}))); },
                                           {"ResidualActor::forward()", "[N, 21]", "features 8 + g 6 + base action 7",
                                            "[2, 20]"}));
  std::vector<float> f(8), g(5), base(7), action(7, 3.f);
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { actor.act_into(f, g, base, action); },
                                           {"act_into()", "g 6", "got 8, 5, 7, 7 and 0"}));
  for (float v : action) EXPECT_EQ(v, 3.f);  // untouched
  ResidualActor<float> empty;
  std::vector<float> f256(256), g256(256);
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { empty.act_into(f256, g256, base, action); },
                                           {"act_into()", "default-constructed"}));
  ResidualCritic<float> critic(small_critic(), gen);
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { (void)critic.forward(Var<float>(Tensor<float>::zeros({2, 21})), Var<float>(Tensor<float>::zeros({2, 6}))); },
      {"ResidualCritic::forward()", "delta [N, 7]", "delta [2, 6]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] {
        (void)fec::policy::residual_obs(Tensor<float>::zeros({2, 8}), Tensor<float>::zeros({3, 6}),
                                        Tensor<float>::zeros({2, 7}));
      },
      {"residual_obs()", "[2, 8], [3, 6] and [2, 7]"}));
}

TEST(ResidualCritic, TwinCriticsAreIndependentAndShapedNBy1) {
  fec::Generator gen(6);
  ResidualCritic<float> c1(small_critic(), gen), c2(small_critic(), gen);
  const Var<float> obs(fec::randn<float>({4, 21}, gen)), delta(fec::randn<float>({4, 7}, gen));
  const Tensor<float> q1 = c1.forward(obs, delta).value(), q2 = c2.forward(obs, delta).value();
  ASSERT_EQ(q1.shape(), (fec::Shape{4, 1}));
  EXPECT_NE(q1[0], q2[0]);  // different draws of the generator
  // The critic reads delta: another delta, another Q.
  const Tensor<float> q1b = c1.forward(obs, Var<float>(fec::randn<float>({4, 7}, gen))).value();
  EXPECT_NE(q1[0], q1b[0]);
}

TEST(ResidualTd3, FecFinetuneUpdateRunsAndMovesDeltaOffZero) {
  fec::Generator gen(7);
  // The paper's network sizes, 256 BC features, d_g = 256; a batch of 32 keeps it quick.
  ResidualActor<float> actor({}, gen);
  ResidualCritic<float> c1({}, gen), c2({}, gen);
  fec::rl::TD3Options o = fec::rl::fec_finetune();
  o.batch_size = 32;
  fec::rl::TD3<ResidualActor<float>, ResidualCritic<float>, float> agent(std::move(actor), std::move(c1),
                                                                         std::move(c2), o);
  const index_t n = 32, d = agent.actor().obs_dim();
  fec::rl::TD3Batch<float> batch{fec::randn<float>({n, d}, gen), fec::rand_uniform<float>({n, 7}, gen, -0.1f, 0.1f),
                                 fec::randn<float>({n, 1}, gen), fec::randn<float>({n, d}, gen),
                                 Tensor<float>::zeros({n, 1})};
  const Tensor<float> probe = batch.obs.narrow0(0, 4).clone();
  Tensor<float> before = agent.act(probe);
  for (index_t i = 0; i < before.numel(); ++i) ASSERT_EQ(before[i], 0.f);
  const fec::rl::TD3Stats s1 = agent.update(batch, gen);
  EXPECT_FALSE(s1.actor_updated);  // policy_delay 2
  EXPECT_TRUE(std::isfinite(s1.critic_loss));
  for (index_t i = 0; i < before.numel(); ++i) EXPECT_EQ(agent.act(probe)[i], 0.f);  // the critic step alone
  const fec::rl::TD3Stats s2 = agent.update(batch, gen);
  ASSERT_TRUE(s2.actor_updated);
  EXPECT_TRUE(std::isfinite(s2.actor_loss));
  const Tensor<float> after = agent.act(probe);
  double moved = 0;
  for (index_t i = 0; i < after.numel(); ++i) {
    moved += std::abs(after[i]);
    EXPECT_LE(std::abs(after[i]), i % 7 == 6 ? 2.f : 0.1f);
  }
  EXPECT_GT(moved, 0.0);
  EXPECT_EQ(agent.step(), 2);
}

}  // namespace FEC_TEST_UNIT
