// tests/policy/sfp_toy_test.cpp: what flow policies are for, on a 2-D toy (the toy itself:
// examples/sfp_toy/sfp_toy.hpp, shared with the sfp_toy program that draws it).
// Demonstrations go from (0, 0) to (0, 1) around an obstacle at (0, 0.5), left or right, 30/70.
// A FlowVelocityMLP trained on SFP's stabilised target (sigma0 = 0.05, k = 2.5: the SFP
// authors' toy values) and rolled out with FlowStream from the start plus N(0, sigma0^2) ends
// in the two modes within 10 percentage points of the demonstrated split, with fewer than 5% of
// the rollouts between them (|x| < 0.25 at mid-course). An MSE-regression policy on the same
// data collapses onto the mean, between the modes. Fixed seeds.
#include "sfp_toy.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

namespace toy = fec::examples::sfp_toy;

TEST(SfpToy, FlowKeepsBothModesRegressionCollapses) {
  const toy::SfpToyOptions o;  // 2,000 demonstrations, 3,000 + 1,500 Adam steps, 500 rollouts
  fec::Generator gen(0);
  const fec::Tensor<float> demos = toy::demonstrations(o, gen);
  const toy::FlowNet v = toy::train_flow(demos, o, gen);
  const auto rollouts = toy::flow_rollouts(v, o, gen);
  ASSERT_EQ(rollouts.size(), 500u);
  ASSERT_EQ(rollouts.front().size(), 8u);
  const toy::Split flow = toy::classify(rollouts);
  std::printf(
      "SFP rollouts: right %.3f, left %.3f, between %.3f (demonstrated "
      "0.7 / 0.3)\n",
      flow.right, flow.left, flow.between);
  EXPECT_NEAR(flow.right, o.right_share, 0.10);
  EXPECT_NEAR(flow.left, 1 - o.right_share, 0.10);
  EXPECT_LT(flow.between, 0.05);

  // MSE regression of the whole chunk (from a constant input: nothing tells the modes apart).
  fec::Generator g2(1);
  const toy::ChunkRegressor reg = toy::train_regression(demos, o, g2);
  const double reg_mid = toy::mid_x(toy::regression_trajectory(reg, o.chunk));
  std::printf("MSE regression: mid-course x %.3f (the mean of the modes is %.3f)\n", reg_mid, 0.4 * 0.4875);
  EXPECT_LT(std::abs(reg_mid), 0.25);  // between the modes: it collapsed onto the mean
  EXPECT_NEAR(reg_mid, 0.4 * 0.5 * std::sin(3.0 * std::numbers::pi / 7.0), 0.06);
}

// The demonstrations are what the toy says: two curves, split by the seed's draws near 70/30,
// each starting at (0, 0) and ending at (0, 1), at +-0.487 mid-course.
TEST(SfpToy, DemonstrationsAreTheTwoModes) {
  const toy::SfpToyOptions o;
  fec::Generator gen(0);
  const fec::Tensor<float> demos = toy::demonstrations(o, gen);
  ASSERT_EQ(demos.shape(), (fec::Shape{2000, 8, 2}));
  std::vector<toy::Trajectory> all;
  for (fec::index_t n = 0; n < demos.size(0); ++n) {
    all.push_back(toy::demonstration(demos, n));
    EXPECT_NEAR(std::abs(toy::mid_x(all.back())), 0.5 * std::sin(3.0 * std::numbers::pi / 7.0), 1e-6);
    EXPECT_FLOAT_EQ(all.back().front()[1], 0.0f);
    EXPECT_FLOAT_EQ(all.back().back()[1], 1.0f);
    EXPECT_NEAR(all.back().back()[0], 0.0f, 1e-6);
  }
  const toy::Split s = toy::classify(all);
  EXPECT_EQ(s.between, 0.0);
  EXPECT_NEAR(s.right, 0.7, 0.03);           // 2,000 Bernoulli(0.7) draws: sd 0.01
  EXPECT_NEAR(s.right + s.left, 1.0, 1e-9);  // 2,000 sums of 1/2000
}

TEST(SfpToy, BadOptionsAreRefusedNamingTheCall) {
  fec::Generator gen(0);
  toy::SfpToyOptions o;
  o.chunk = 4;
  fec::testing::expect_error<fec::ValueError>([&] { (void)toy::demonstrations(o, gen); },
                                              "sfp_toy::demonstrations(): chunk must be >= 5");
  o = {};
  o.right_share = 1.5;
  fec::testing::expect_error<fec::ValueError>([&] { (void)toy::demonstrations(o, gen); },
                                              "right_share must be in [0, 1], got 1.5");
  fec::Generator fresh(0);
  EXPECT_EQ(gen.uniform01(), fresh.uniform01());  // the refused calls drew nothing
  o = {};
  o.demos = 4;
  const fec::Tensor<float> demos = toy::demonstrations(o, gen);
  o.chunk = 6;
  fec::Generator before = gen;
  fec::testing::expect_error<fec::ShapeError>([&] { (void)toy::train_flow(demos, o, gen); },
                                              "sfp_toy::train_flow(): expected demonstrations [N, 6, 2]");
  fec::testing::expect_error<fec::ShapeError>([&] { (void)toy::train_regression(demos, o, gen); },
                                              "sfp_toy::train_regression(): expected demonstrations [N, 6, 2]");
  EXPECT_EQ(gen.uniform01(), before.uniform01());  // no weights were drawn before the refusal
  fec::testing::expect_error<fec::ValueError>([&] { (void)toy::classify({}); }, "sfp_toy::classify(): no trajectories");
  fec::testing::expect_error<fec::ValueError>([&] { (void)toy::mid_x(toy::Trajectory(4)); },
                                              "a trajectory of 4 points has no points 3 and 4");
}

}  // namespace FEC_TEST_UNIT
