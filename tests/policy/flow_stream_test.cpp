// tests/policy/flow_stream_test.cpp: policy::FlowStream, the point-by-point integration of a
// chunk: exactness where a method must be exact (Euler on a constant field, Heun and RK4 on a
// field linear in t), the order of the errors on dx/dt = x (Euler > Heun > RK4), one point per
// call with t at the chunk's times, and refused options, spans and velocities.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "fec/policy/flow_stream.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::index_t;
using fec::policy::FlowIntegrator;
using fec::policy::FlowStream;
using fec::testing::throws_with;

// Runs a whole chunk from `start`; returns the last point.
template <class V>
std::vector<double> run(FlowIntegrator m, index_t chunk, index_t steps, std::vector<double> start, V v) {
  FlowStream<double> s({.dim = static_cast<index_t>(start.size()), .chunk = chunk, .steps_per_point = steps, .method = m});
  s.begin(start);
  std::vector<double> out(start.size());
  while (!s.done()) s.next(v, std::span<double>(out));
  return out;
}

TEST(FlowStream, ExactWhereTheMethodIsExact) {
  auto constant = [](std::span<const double>, double, std::span<double> v) { v[0] = 1.5; v[1] = -2.0; };
  const auto e = run(FlowIntegrator::euler, 8, 1, {0.25, 1.0}, constant);
  EXPECT_NEAR(e[0], 1.75, 1e-12);
  EXPECT_NEAR(e[1], -1.0, 1e-12);
  // dx/dt = 2t: x(1) = x(0) + 1. Heun (trapezoid) and RK4 are exact; Euler (left sums) is not.
  auto linear = [](std::span<const double>, double t, std::span<double> v) { v[0] = 2 * t; };
  EXPECT_NEAR(run(FlowIntegrator::heun, 5, 1, {0.0}, linear)[0], 1.0, 1e-12);
  EXPECT_NEAR(run(FlowIntegrator::rk4, 5, 1, {0.0}, linear)[0], 1.0, 1e-12);
  EXPECT_NEAR(run(FlowIntegrator::euler, 5, 1, {0.0}, linear)[0], 0.75, 1e-12);  // 2 (0 + 1 + 2 + 3) / 16
}

TEST(FlowStream, ErrorsShrinkWithTheOrder) {
  auto grow = [](std::span<const double> x, double, std::span<double> v) { v[0] = x[0]; };
  const double exact = std::exp(1.0);
  const double e1 = std::abs(run(FlowIntegrator::euler, 8, 1, {1.0}, grow)[0] - exact);
  const double e2 = std::abs(run(FlowIntegrator::heun, 8, 1, {1.0}, grow)[0] - exact);
  const double e4 = std::abs(run(FlowIntegrator::rk4, 8, 1, {1.0}, grow)[0] - exact);
  EXPECT_GT(e1, 10 * e2);
  EXPECT_GT(e2, 100 * e4);
  EXPECT_LT(e4, 1e-4);
  // More steps per point: Euler's error falls about linearly.
  const double e1x4 = std::abs(run(FlowIntegrator::euler, 8, 4, {1.0}, grow)[0] - exact);
  EXPECT_NEAR(e1 / e1x4, 4.0, 0.6);
}

TEST(FlowStream, OnePointPerCallAtTheChunkTimes) {
  FlowStream<float> s({.dim = 1, .chunk = 4, .steps_per_point = 2, .method = FlowIntegrator::euler});
  std::vector<double> times;
  auto v = [&](std::span<const float>, double t, std::span<float> out) {
    times.push_back(t);
    out[0] = 3.0f;
  };
  const float start = 0.0f;
  s.begin(std::span<const float>(&start, 1));
  float out = 0;
  for (int i = 1; i <= 3; ++i) {
    s.next(v, std::span<float>(&out, 1));
    EXPECT_EQ(s.position(), i);
    EXPECT_NEAR(out, float(i), 1e-6);  // x(tau_i) = 3 tau_i = i
  }
  EXPECT_TRUE(s.done());
  ASSERT_EQ(times.size(), 6u);
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(times[k], k / 6.0, 1e-12);
  EXPECT_TRUE(throws_with<fec::Error>([&] { s.next(v, std::span<float>(&out, 1)); }, {"the chunk is done"}));
}

TEST(FlowStream, RefusesBadOptionsSpansAndVelocities) {
  EXPECT_TRUE(throws_with<fec::ValueError>([] { FlowStream<float>({.dim = 2, .chunk = 1}); }, {"at least 2 points", "got 1"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([] { FlowStream<float>({.dim = 2, .chunk = 8, .steps_per_point = 0}); },
                                           {"steps_per_point must be >= 1, got 0"}));
  FlowStream<double> s({.dim = 2, .chunk = 3});
  const std::vector<double> bad{1.0, std::nan("")};
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { s.begin(bad); }, {"start[1]"}));
  const std::vector<double> three{1, 2, 3};
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { s.begin(three); }, {"expected 2 values, got 3"}));
  const std::vector<double> start{1.0, 2.0};
  s.begin(start);
  std::vector<double> out(2);
  auto nan_v = [](std::span<const double>, double, std::span<double> v) { v[0] = 0; v[1] = std::nan(""); };
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { s.next(nan_v, std::span<double>(out)); }, {"x[1]", "point 1"}));
  EXPECT_EQ(s.position(), 0);
  EXPECT_EQ(s.current()[1], 2.0);
}

}  // namespace FEC_TEST_UNIT
