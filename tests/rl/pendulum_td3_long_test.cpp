// tests/rl/pendulum_td3_long_test.cpp (label long): TD3 from scratch reaches a mean evaluation
// return >= -200 over 10 episodes within 20,000 Pendulum-v1 steps for seeds 0, 1 and 2 (issue
// 10; rl-baselines3-zoo: -151.9 +- 90.2 at 20k steps). Minutes per seed on two cores.
#include <gtest/gtest.h>

#include <cstdio>

#include "pendulum_td3.hpp"

namespace FEC_TEST_UNIT {

class PendulumTd3Long : public ::testing::TestWithParam<int> {};

TEST_P(PendulumTd3Long, ReachesMinus200Within20kSteps) {
  fec::examples::PendulumTd3Config cfg;
  cfg.seed = static_cast<std::uint64_t>(GetParam());
  cfg.steps = 20000;
  const auto curve = fec::examples::train_pendulum_td3(cfg);
  ASSERT_EQ(curve.size(), 20u);
  std::printf("seed %d: final mean return %.2f (10 episodes) after %ld steps, %.1f s\n", GetParam(),
              curve.back().mean_return, static_cast<long>(curve.back().step), curve.back().wall_s);
  EXPECT_GE(curve.back().mean_return, -200.0);
}

INSTANTIATE_TEST_SUITE_P(Seeds, PendulumTd3Long, ::testing::Values(0, 1, 2));

}  // namespace FEC_TEST_UNIT
