// tests/policy/reward_test.cpp: rl::fec_reward (Eqs. 14-15) on hand-computed cases: the step
// and delta penalties (arm dims only), success, timeout as a truncation, the clip range, a
// broken step, and refused input.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include "fec/rl/reward.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::rl::fec_reward;
using fec::rl::FecRewardEvents;
using fec::rl::FecRewardOptions;

std::span<const float> span_of(const std::vector<float>& v) { return v; }

TEST(FecReward, StepAndArmDeltaPenalty) {
  // sum of squares over the 6 arm dims: 0.01 + 0.04 + 0 + 0.09 + 0 + 0.01 = 0.15; the gripper's
  // 2.0 is not penalised. r = -0.005 - 0.02 * 0.15 = -0.008.
  const std::vector<float> delta{0.1f, -0.2f, 0.f, 0.3f, 0.f, 0.1f, 2.0f};
  const auto r = fec_reward(span_of(delta), {});
  EXPECT_NEAR(r.reward, -0.008, 1e-8);
  EXPECT_FALSE(r.terminated);
  EXPECT_FALSE(r.truncated);
  const std::vector<float> zero(7, 0.f);
  EXPECT_DOUBLE_EQ(fec_reward(span_of(zero), {}).reward, -0.005);
}

TEST(FecReward, SuccessTerminates) {
  const std::vector<float> delta{0.1f, 0.1f, 0.1f, 0.1f, 0.1f, 0.1f, 0.f};  // sum sq 0.06
  const auto r = fec_reward(span_of(delta), {.success = true});
  EXPECT_NEAR(r.reward, 120.0 - 0.005 - 0.02 * 0.06, 1e-6);
  EXPECT_TRUE(r.terminated);
  EXPECT_FALSE(r.truncated);
  // Success at the last step wins over the timeout: no -25, terminated, not truncated.
  const auto both = fec_reward(span_of(delta), {.success = true, .timeout = true});
  EXPECT_NEAR(both.reward, r.reward, 1e-12);
  EXPECT_TRUE(both.terminated);
  EXPECT_FALSE(both.truncated);
}

TEST(FecReward, TimeoutWithoutSuccessIsATruncation) {
  const std::vector<float> zero(7, 0.f);
  const auto r = fec_reward(span_of(zero), {.timeout = true});
  EXPECT_DOUBLE_EQ(r.reward, -25.005);
  EXPECT_FALSE(r.terminated);  // bootstrapped
  EXPECT_TRUE(r.truncated);
}

TEST(FecReward, ClippedToTheRange) {
  // Huge arm deltas: -0.005 - 0.02 * 6 * 100^2 = -1200.005 -> -50; with success still -50
  // (120 - 1200 = -1080).
  const std::vector<float> big{100.f, 100.f, 100.f, 100.f, 100.f, 100.f, 0.f};
  EXPECT_DOUBLE_EQ(fec_reward(span_of(big), {}).reward, -50.0);
  EXPECT_DOUBLE_EQ(fec_reward(span_of(big), {.success = true}).reward, -50.0);
  // A larger bonus is cut at 150.
  const std::vector<float> zero(7, 0.f);
  EXPECT_DOUBLE_EQ(fec_reward(span_of(zero), {.success = true}, {.success_bonus = 500.0}).reward, 150.0);
}

TEST(FecReward, BrokenStepGivesMinus20AndTerminates) {
  const std::vector<float> delta{0.1f, 0.f, 0.f, 0.f, 0.f, 0.f, 1.f};
  for (const bool success : {false, true}) {
    const auto r = fec_reward(span_of(delta), {.success = success, .timeout = true, .broken = true});
    EXPECT_DOUBLE_EQ(r.reward, -20.0);
    EXPECT_TRUE(r.terminated);
    EXPECT_FALSE(r.truncated);
  }
}

TEST(FecReward, OptionsAndTensorOverload) {
  // 3 arm dims + gripper; constants changed: r = -0.1 - 1.0 * (1 + 4 + 0) = -5.1.
  const FecRewardOptions o{.action_dim = 4, .step_penalty = 0.1, .delta_penalty = 1.0};
  const std::vector<double> dv{1.0, -2.0, 0.0, 5.0};
  const fec::Tensor<double> d = fec::Tensor<double>::from({4}, dv);
  EXPECT_DOUBLE_EQ(fec_reward(d, {}, o).reward, -5.1);
}

TEST(FecReward, RefusesBadInput) {
  using fec::testing::throws_with;
  const std::vector<float> six(6, 0.f);
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { (void)fec_reward(span_of(six), {}); },
                                           {"fec_reward()", "7 values", "got 6"}));
  std::vector<float> nan(7, 0.f);
  nan[2] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { (void)fec_reward(span_of(nan), {}); },
                                           {"fec_reward()", "delta[2]", "not finite"}));
  // A NaN delta is refused even on a broken step: the caller's bug, not the simulator's.
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { (void)fec_reward(span_of(nan), {.broken = true}); },
                                           {"delta[2]"}));
  const std::vector<float> zero(7, 0.f);
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { (void)fec_reward(span_of(zero), {}, {.min_reward = 10.0, .max_reward = -10.0}); },
      {"min_reward <= max_reward", "[10, -10]"}));
}

}  // namespace FEC_TEST_UNIT
