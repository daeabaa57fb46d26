// tests/policy/flow_matching_test.cpp: the flow-matching targets of fec/policy/flow_matching.hpp
// against hand computations: rectified flow's x_t and x1 - x0; SFP's piecewise-linear chunk
// path and slope (t = 1 in the last segment), its stabilised target with sigma0 = 0.4, k = 10,
// and its k = 0 form (the noise-free velocity); seeded sampling; refused constants and shapes.
#include <gtest/gtest.h>

#include <cmath>

#include "fec/policy/flow_matching.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::Tensor;
using fec::testing::throws_with;

TEST(FlowMatching, RectifiedFlowTarget) {
  const Tensor<double> x1 = Tensor<double>::from({2, 2}, {1.0, 2.0, -1.0, 0.5});
  const Tensor<double> x0 = Tensor<double>::from({2, 2}, {0.0, 1.0, 3.0, -0.5});
  const Tensor<double> t = Tensor<double>::from({2, 1}, {0.25, 1.0});
  const auto f = fec::policy::rectified_flow_target(x1, x0, t);
  EXPECT_DOUBLE_EQ(f.x.at({0, 0}), 0.25);            // 0.75 * 0 + 0.25 * 1
  EXPECT_DOUBLE_EQ(f.x.at({0, 1}), 0.75 + 0.5);      // 0.75 * 1 + 0.25 * 2
  EXPECT_DOUBLE_EQ(f.x.at({1, 0}), -1.0);            // t = 1: the data point
  EXPECT_DOUBLE_EQ(f.velocity.at({0, 1}), 1.0);      // 2 - 1
  EXPECT_DOUBLE_EQ(f.velocity.at({1, 0}), -4.0);     // -1 - 3
  EXPECT_DOUBLE_EQ(f.t.at({1, 0}), 1.0);
}

TEST(FlowMatching, ChunkPathIsPiecewiseLinearWithItsSlope) {
  // H = 3 points 0, 2, 3 at tau = 0, 0.5, 1 (one dimension), four rows at different times.
  const Tensor<double> chunks = Tensor<double>::from({4, 3, 1}, {0, 2, 3, 0, 2, 3, 0, 2, 3, 0, 2, 3});
  const Tensor<double> t = Tensor<double>::from({4, 1}, {0.0, 0.25, 0.75, 1.0});
  const auto [pos, vel] = fec::policy::chunk_path(chunks, t);
  const double want_pos[4] = {0.0, 1.0, 2.5, 3.0}, want_vel[4] = {4.0, 4.0, 2.0, 2.0};
  for (int r = 0; r < 4; ++r) {
    EXPECT_DOUBLE_EQ(pos.at({r, 0}), want_pos[r]) << "row " << r;
    EXPECT_DOUBLE_EQ(vel.at({r, 0}), want_vel[r]) << "row " << r;
  }
}

TEST(FlowMatching, SfpStabilisedTargetAndItsNoiseFreeForm) {
  const Tensor<double> chunks = Tensor<double>::from({1, 3, 2}, {0, 1, 2, 1, 3, -1});
  const Tensor<double> t = Tensor<double>::from({1, 1}, {0.25});
  const Tensor<double> eps = Tensor<double>::from({1, 2}, {1.0, -2.0});
  // sigma(0.25) = (1, 1), sigma_dot = ((2 - 0) 2, (1 - 1) 2) = (4, 0); eta = 0.4 e^-2.5 eps.
  const double s = 0.4 * 0.0820849986238988;
  const auto f = fec::policy::sfp_flow_target(chunks, eps, t, {.sigma0 = 0.4, .k = 10.0});
  EXPECT_NEAR(f.x.at({0, 0}), 1.0 + s, 1e-12);
  EXPECT_NEAR(f.x.at({0, 1}), 1.0 - 2 * s, 1e-12);
  EXPECT_NEAR(f.velocity.at({0, 0}), 4.0 - 10 * s, 1e-12);
  EXPECT_NEAR(f.velocity.at({0, 1}), 0.0 + 20 * s, 1e-12);
  // k = 0: the velocity is the chunk's slope exactly, the point is blurred by sigma0 eps.
  const auto g = fec::policy::sfp_flow_target(chunks, eps, t, {.sigma0 = 0.2, .k = 0.0});
  EXPECT_DOUBLE_EQ(g.velocity.at({0, 0}), 4.0);
  EXPECT_DOUBLE_EQ(g.velocity.at({0, 1}), 0.0);
  EXPECT_DOUBLE_EQ(g.x.at({0, 0}), 1.2);
  EXPECT_DOUBLE_EQ(g.x.at({0, 1}), 0.6);
}

TEST(FlowMatching, SampledTargetsAreSeeded) {
  fec::Generator data_gen(0);
  const Tensor<float> chunks = fec::randn<float>({64, 8, 7}, data_gen);
  fec::Generator a(5), b(5);
  const auto fa = fec::policy::sfp_flow_target(chunks, a, {});
  const auto fb = fec::policy::sfp_flow_target(chunks, b, {});
  for (fec::index_t i = 0; i < fa.x.numel(); ++i) ASSERT_EQ(fa.x.data()[i], fb.x.data()[i]);
  for (fec::index_t i = 0; i < 64; ++i) {
    EXPECT_GE(fa.t.data()[i], 0.0f);
    EXPECT_LE(fa.t.data()[i], 1.0f);
  }
  const auto ra = fec::policy::rectified_flow_target(chunks, a);
  EXPECT_EQ(ra.x.shape(), chunks.shape());
  // The noise is drawn: the sampled eps has about unit variance, so the recovered
  // eta / (sigma0 exp(-k t)) does too.
  double sq = 0;
  auto [pos, vel] = fec::policy::chunk_path(chunks, fa.t);
  for (fec::index_t r = 0; r < 64; ++r)
    for (fec::index_t j = 0; j < 7; ++j) {
      const double e = (fa.x.at({r, j}) - pos.at({r, j})) / (0.4 * std::exp(-10.0 * fa.t.at({r, 0})));
      sq += e * e;
    }
  EXPECT_NEAR(sq / (64 * 7), 1.0, 0.2);
}

TEST(FlowMatching, RefusesBadConstantsAndShapes) {
  const Tensor<double> chunks = Tensor<double>::zeros({2, 4, 3});
  const Tensor<double> t = Tensor<double>::full({2, 1}, 0.5);
  const Tensor<double> eps = Tensor<double>::zeros({2, 3});
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::policy::sfp_flow_target(chunks, eps, t, {.sigma0 = 0.0}); },
                                           {"sigma0 must be > 0, got 0"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::policy::sfp_flow_target(chunks, eps, t, {.sigma0 = 0.4, .k = -1}); },
                                           {"k must be >= 0, got -1"}));
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { fec::policy::chunk_path(Tensor<double>::zeros({2, 1, 3}), t); }, {"at least 2 points", "H = 1"}));
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { fec::policy::chunk_path(chunks, Tensor<double>::from({2, 1}, {0.5, 1.5})); }, {"t[1] = 1.5"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { fec::policy::sfp_flow_target(chunks, Tensor<double>::zeros({2, 4}), t); }, {"eps [2, 4]", "[2, 3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { fec::policy::rectified_flow_target(eps, Tensor<double>::zeros({2, 2}), t); }, {"noise [2, 2]", "[2, 3]"}));
}

}  // namespace FEC_TEST_UNIT
