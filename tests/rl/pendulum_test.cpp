// tests/rl/pendulum_test.cpp: examples/pendulum's Pendulum-v1 against hand-computed steps of
// gymnasium's formulas (REFERENCES.md section 2), its reset distribution and time limit, and
// the TD3 training loop's determinism (a short run: same seed, bitwise the same curve).
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "pendulum_td3.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::examples::Pendulum;

struct Expected {
  double th, thdot, reward;
};

Expected one_step(double th, double thdot, double u) {
  Pendulum env;
  env.reset(0);
  env.set_state(th, thdot);
  const auto& r = env.step(std::span<const double>(&u, 1));
  EXPECT_DOUBLE_EQ(r.observation[0], std::cos(env.theta()));
  EXPECT_DOUBLE_EQ(r.observation[1], std::sin(env.theta()));
  EXPECT_DOUBLE_EQ(r.observation[2], env.theta_dot());
  EXPECT_FALSE(r.terminated);
  EXPECT_FALSE(r.truncated);
  return {env.theta(), env.theta_dot(), r.reward};
}

TEST(Pendulum, StepsMatchHandComputedValues) {
  // th = 1, thdot = 0.5, u = 1.5: cost = 1 + 0.1 * 0.25 + 0.001 * 2.25 = 1.02725;
  // thdot' = 0.5 + (15 sin 1 + 3 * 1.5) * 0.05 = 0.5 + (12.622064772118 + 4.5) * 0.05 = 1.356103238606;
  // th' = 1 + 1.356103238606 * 0.05 = 1.067805161930.
  Expected e = one_step(1.0, 0.5, 1.5);
  EXPECT_NEAR(e.reward, -1.02725, 1e-12);
  EXPECT_NEAR(e.thdot, 1.356103238606, 1e-11);
  EXPECT_NEAR(e.th, 1.067805161930, 1e-11);
  // th = 4 (normalised to 4 - 2 pi = -2.283185307180), thdot = -0.3, u = 5 clipped to 2:
  // cost = 5.212935146920 + 0.009 + 0.004 = 5.225935146920;
  // thdot' = -0.3 + (15 sin 4 + 6) * 0.05 = -0.3 + (-11.352037429618 + 6) * 0.05 = -0.567601871481.
  e = one_step(4.0, -0.3, 5.0);
  EXPECT_NEAR(e.reward, -5.225935146920, 1e-11);
  EXPECT_NEAR(e.thdot, -0.567601871481, 1e-11);
  EXPECT_NEAR(e.th, 4.0 - 0.567601871481 * 0.05, 1e-11);
  // th = 1, thdot = 7.9, u = 2: thdot' = 7.9 + (12.622064772118 + 6) * 0.05 = 8.831 -> clipped to 8;
  // cost = 1 + 0.1 * 62.41 + 0.004 = 7.245.
  e = one_step(1.0, 7.9, 2.0);
  EXPECT_DOUBLE_EQ(e.thdot, 8.0);
  EXPECT_NEAR(e.th, 1.4, 1e-15);
  EXPECT_NEAR(e.reward, -7.245, 1e-12);
}

TEST(Pendulum, AngleNormalizeIsNumpysFloorMod) {
  EXPECT_NEAR(Pendulum::angle_normalize(4.0), 4.0 - 2 * std::numbers::pi, 1e-15);
  EXPECT_NEAR(Pendulum::angle_normalize(-4.0), -4.0 + 2 * std::numbers::pi, 1e-15);
  EXPECT_NEAR(Pendulum::angle_normalize(0.5), 0.5, 1e-15);
  EXPECT_NEAR(Pendulum::angle_normalize(std::numbers::pi), -std::numbers::pi, 1e-15);  // [-pi, pi)
}

TEST(Pendulum, ResetDrawsFromGymnasiumsRangesAndTruncatesAt200) {
  Pendulum env;
  double max_th = 0, max_thdot = 0;
  for (std::uint64_t s = 0; s < 500; ++s) {
    const auto& o = env.reset(s);
    max_th = std::max(max_th, std::abs(env.theta()));
    max_thdot = std::max(max_thdot, std::abs(env.theta_dot()));
    EXPECT_DOUBLE_EQ(o[2], env.theta_dot());
  }
  EXPECT_LE(max_th, std::numbers::pi);
  EXPECT_GT(max_th, 3.0);  // the range is used, not a narrower one
  EXPECT_LE(max_thdot, 1.0);
  EXPECT_GT(max_thdot, 0.95);
  env.reset(3);
  const double th0 = env.theta();
  env.reset(3);
  EXPECT_EQ(env.theta(), th0);
  const double u = 0.0;
  for (int t = 1; t <= 200; ++t) {
    const auto& r = env.step(std::span<const double>(&u, 1));
    EXPECT_FALSE(r.terminated);
    EXPECT_EQ(r.truncated, t == 200);
  }
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([&] { env.step(std::span<const double>(&u, 1)); },
                                                         {"Pendulum::step()", "200", "reset()"}));
  env.reset(3);
  const double two[2] = {0, 0};
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>([&] { env.step(two); }, {"Pendulum::step()", "got 2"}));
  EXPECT_EQ(env.action_low()[0], -2.0);
  EXPECT_EQ(env.action_high()[0], 2.0);
}

fec::examples::PendulumTd3Config short_config(std::uint64_t seed) {
  fec::examples::PendulumTd3Config cfg;
  cfg.seed = seed;
  cfg.steps = 1200;
  cfg.eval_every = 400;
  cfg.eval_episodes = 2;
  cfg.hidden = 32;
  cfg.td3.batch_size = 64;
  cfg.td3.start_steps = 400;
  return cfg;
}

TEST(PendulumTd3, SameSeedGivesBitwiseTheSameCurve) {
  const auto a = fec::examples::train_pendulum_td3(short_config(5));
  const auto b = fec::examples::train_pendulum_td3(short_config(5));
  const auto c = fec::examples::train_pendulum_td3(short_config(6));
  ASSERT_EQ(a.size(), 3u);
  ASSERT_EQ(b.size(), 3u);
  bool differs = false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].step, b[i].step);
    EXPECT_EQ(a[i].mean_return, b[i].mean_return) << "point " << i;  // bitwise
    EXPECT_EQ(a[i].min_return, b[i].min_return);
    EXPECT_EQ(a[i].max_return, b[i].max_return);
    differs = differs || a[i].mean_return != c[i].mean_return;
  }
  EXPECT_TRUE(differs) << "another seed gave the same curve";
}

}  // namespace FEC_TEST_UNIT
