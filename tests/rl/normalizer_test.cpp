// tests/rl/normalizer_test.cpp: rl::RunningNormalizer: the merged statistics equal the direct
// ones of all data seen (with SB3's 1e-4 pseudo count), normalised data has mean 0 and std 1,
// denormalize inverts normalize, the state dict round-trips, bad input is refused.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "fec/core/random.hpp"
#include "fec/rl/normalizer.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::Tensor;

TEST(RunningNormalizer, MergedStatisticsEqualTheDirectOnes) {
  fec::Generator gen(5);
  fec::rl::RunningNormalizer<float> norm({.dim = 2});
  Tensor<float> all = Tensor<float>::empty({300, 2});
  for (fec::index_t i = 0; i < 300; ++i) {
    all.at({i, 0}) = float(gen.normal(3.0, 2.0));
    all.at({i, 1}) = float(gen.uniform(-10, 0));
  }
  for (int b = 0; b < 3; ++b) norm.update(all.narrow0(100 * b, 100));
  for (int d = 0; d < 2; ++d) {
    double m = 0, v = 0;
    for (fec::index_t i = 0; i < 300; ++i) m += all.at({i, d});
    m /= 300;
    for (fec::index_t i = 0; i < 300; ++i) v += (all.at({i, d}) - m) * (all.at({i, d}) - m);
    v /= 300;
    // the prior (mean 0, var 1, count 1e-4) weighs 1e-4 / 300 of the result
    EXPECT_NEAR(norm.mean()[d], m, 1e-4 * std::abs(m) + 1e-5);
    EXPECT_NEAR(norm.var()[d], v, 1e-4 * v);
  }
  EXPECT_NEAR(norm.count(), 300.0001, 1e-3);
  Tensor<float> y = norm.normalize(all);
  double s = 0, s2 = 0;
  for (fec::index_t i = 0; i < 300; ++i) s += y.at({i, 0}), s2 += y.at({i, 0}) * y.at({i, 0});
  EXPECT_NEAR(s / 300, 0.0, 1e-3);
  EXPECT_NEAR(s2 / 300, 1.0, 1e-3);
  const Tensor<float> back = norm.denormalize(y);
  for (fec::index_t i = 0; i < all.numel(); ++i) EXPECT_NEAR(back[i], all[i], 1e-4f * (1 + std::abs(all[i])));
}

TEST(RunningNormalizer, ClipAndStateDict) {
  fec::rl::RunningNormalizer<float> a({.dim = 1, .clip = 2.0});
  a.update(Tensor<float>::from({4, 1}, {1, 2, 3, 4}));
  const Tensor<float> y = a.normalize(Tensor<float>::from({2}, {100, -100}).reshape({2, 1}));
  EXPECT_EQ(y[0], 2.0f);
  EXPECT_EQ(y[1], -2.0f);
  fec::rl::RunningNormalizer<float> b({.dim = 1, .clip = 2.0});
  fec::nn::load_state_dict(b, fec::nn::state_dict<float>(a));
  EXPECT_EQ(b.mean()[0], a.mean()[0]);
  EXPECT_EQ(b.var()[0], a.var()[0]);
  EXPECT_EQ(b.count(), a.count());
  EXPECT_EQ(fec::nn::state_dict<float>(a).size(), 3u);
}

TEST(RunningNormalizer, BadInputIsRefused) {
  fec::rl::RunningNormalizer<float> n({.dim = 3});
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>([&] { n.update(Tensor<float>::zeros({4, 2})); },
                                                         {"RunningNormalizer::update()", "[N, 3]", "[4, 2]"}));
  Tensor<float> bad = Tensor<float>::zeros({2, 3});
  bad.at({1, 2}) = std::numeric_limits<float>::quiet_NaN();
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([&] { n.update(bad); },
                                                         {"RunningNormalizer::update()", "sample 1", "dimension 2"}));
  EXPECT_EQ(n.count(), 1e-4f);  // unchanged
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([] { fec::rl::RunningNormalizer<float>({.dim = 0}); },
                                                         {"dim must be >= 1", "got 0"}));
}

}  // namespace FEC_TEST_UNIT
