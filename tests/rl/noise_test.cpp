// tests/rl/noise_test.cpp: exploration noise: Gaussian (measured std, clip bound), Ornstein-
// Uhlenbeck (measured stationary std sigma / sqrt(2 theta), lag-1 correlation 1 - theta dt,
// reset), add_clipped, bad options.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "fec/rl/noise.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

TEST(GaussianNoise, HasItsStdAndRespectsTheClip) {
  fec::Generator gen(1);
  fec::rl::GaussianNoise plain({.sigma = 0.3});
  double s = 0, s2 = 0;
  const int n = 40000;
  std::vector<double> v(2);
  for (int i = 0; i < n / 2; ++i) {
    plain.sample(gen, v);
    for (double x : v) s += x, s2 += x * x;
  }
  const double mean = s / n, sd = std::sqrt(s2 / n - mean * mean);
  EXPECT_NEAR(mean, 0.0, 0.01);
  EXPECT_NEAR(sd, 0.3, 0.3 * 0.03);
  fec::rl::GaussianNoise clipped({.sigma = 0.04, .clip = 0.08});
  double max_abs = 0;
  int at_clip = 0;
  for (int i = 0; i < 10000; ++i) {
    clipped.sample(gen, v);
    for (double x : v) max_abs = std::max(max_abs, std::abs(x)), at_clip += std::abs(x) == 0.08;
  }
  EXPECT_LE(max_abs, 0.08);
  EXPECT_GT(at_clip, 0);  // 2 sigma: about 4.6% of draws are clipped
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([] { fec::rl::GaussianNoise({.sigma = -1}); },
                                                         {"GaussianNoise", "sigma", "-1"}));
}

TEST(OrnsteinUhlenbeckNoise, StationaryStdAndCorrelation) {
  fec::Generator gen(2);
  const double theta = 0.15, sigma = 0.2, dt = 0.01;
  fec::rl::OrnsteinUhlenbeckNoise ou(1, {.theta = theta, .sigma = sigma, .dt = dt});
  double x = 0, prev = 0, s = 0, s2 = 0, sxy = 0;
  const int burn = 20000, n = 400000;
  for (int i = 0; i < burn + n; ++i) {
    ou.sample(gen, std::span<double>(&x, 1));
    if (i >= burn) s += x, s2 += x * x, sxy += x * prev;
    prev = x;
  }
  const double var = s2 / n - (s / n) * (s / n);
  // Exact stationary variance of the discretised process: sigma^2 dt / (1 - (1 - theta dt)^2).
  const double a = 1 - theta * dt, expected_var = sigma * sigma * dt / (1 - a * a);
  EXPECT_NEAR(std::sqrt(var), std::sqrt(expected_var), 0.1 * std::sqrt(expected_var));
  EXPECT_NEAR(sxy / n / (s2 / n), a, 0.01);
  ou.reset();
  EXPECT_EQ(ou.state()[0], 0.0);
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>([&] {
    std::vector<double> two(2);
    ou.sample(gen, two);
  }, {"OrnsteinUhlenbeckNoise::sample()", "expected 1", "got 2"}));
}

TEST(AddClipped, ClipsToTheBounds) {
  std::vector<double> a = {1.9, -1.0}, n = {0.5, 0.2}, lo = {-2, -2}, hi = {2, 2};
  fec::rl::add_clipped(a, n, lo, hi);
  EXPECT_EQ(a[0], 2.0);
  EXPECT_DOUBLE_EQ(a[1], -0.8);
}

}  // namespace FEC_TEST_UNIT
