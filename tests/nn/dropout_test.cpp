// Tests for fec/nn/dropout.hpp: inverted scaling, training vs evaluation, the keep rate,
// determinism from an explicit Generator, the gradient (mask times scale), errors.
#include <gtest/gtest.h>

#include "fec/core.hpp"
#include "fec/nn/dropout.hpp"
#include "layer_fixture.hpp"
#include "support/gradcheck.hpp"

namespace fec {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using testing::layers::throws_with;

TEST(Dropout, ZeroesAboutPAndScalesSurvivors) {
  Generator gen(1);
  const Var<float> x(Tensor<float>::ones({200, 100}));
  const Var<float> y = dropout(x, 0.3, true, gen);
  index_t zeros = 0;
  for (index_t i = 0; i < y.numel(); ++i) {
    const float v = y.value()[i];
    if (v == 0.f) ++zeros;
    else EXPECT_FLOAT_EQ(v, 1.f / 0.7f);
  }
  // 20000 Bernoulli(0.3) draws: sd = sqrt(20000 * 0.21) ~ 65; allow 5 sd.
  EXPECT_NEAR(static_cast<double>(zeros), 6000.0, 325.0);
}

TEST(Dropout, EvalAndZeroPAreTheIdentityAndPOneGivesZeros) {
  Generator gen(2);
  const Var<float> x(randn<float>({4, 5}, gen));
  EXPECT_TRUE(bitwise_equal(dropout(x, 0.5, false, gen).value(), x.value()));
  EXPECT_TRUE(bitwise_equal(dropout(x, 0.0, true, gen).value(), x.value()));
  EXPECT_TRUE(bitwise_equal(dropout(x, 1.0, true, gen).value(), Tensor<float>::zeros({4, 5})));
  nn::Dropout<float> d({.p = 0.5}, gen);
  nn::eval<float>(d);
  EXPECT_TRUE(bitwise_equal(d(x).value(), x.value()));
}

TEST(Dropout, SameSeedSameMask) {
  Generator g1(42), g2(42), g3(43);
  const Var<float> x(Tensor<float>::ones({64}));
  const Tensor<float> a = dropout(x, 0.5, true, g1).value(), b = dropout(x, 0.5, true, g2).value();
  EXPECT_TRUE(bitwise_equal(a, b));
  EXPECT_FALSE(bitwise_equal(a, dropout(x, 0.5, true, g3).value()));
  // Modules: same construction seed, same sequence of masks; a copy continues the same stream.
  Generator s1(7), s2(7);
  nn::Dropout<float> m1({.p = 0.25}, s1), m2({.p = 0.25}, s2);
  EXPECT_TRUE(bitwise_equal(m1(x).value(), m2(x).value()));
  nn::Dropout<float> copy = m1;
  EXPECT_TRUE(bitwise_equal(m1(x).value(), copy(x).value()));
  EXPECT_FALSE(bitwise_equal(m1(x).value(), m1(x).value()));  // the stream moves on
}

TEST(Dropout, GradientIsTheScaledMask) {
  Generator gen(3);
  const Var<double> x = param(randn<double>({6, 7}, gen));
  const Var<double> y = dropout(x, 0.4, true, gen);
  const Tensor<double> g = randn<double>({6, 7}, gen);
  y.backward(g);
  for (index_t i = 0; i < x.numel(); ++i) {
    const double kept = y.value()[i] == 0 ? 0.0 : 1.0 / 0.6;
    EXPECT_NEAR(x.grad()[i], g[i] * kept, 1e-15);
  }
  // Finite differences with a fixed mask: the generator is reset before every call.
  EXPECT_TRUE(testing::gradcheck(
      [](const std::vector<Var<double>>& v) {
        Generator fixed(9);
        return dropout(v[0], 0.4, true, fixed);
      },
      {randn<double>({5, 4}, gen)}));
}

TEST(Dropout, BadPThrows) {
  Generator gen(4);
  const Var<float> x(Tensor<float>::ones({3}));
  EXPECT_TRUE(throws_with<ValueError>([&] { dropout(x, 1.5, true, gen); }, {"dropout()", "[0, 1]", "1.5"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { nn::Dropout<float>({.p = -0.1}, gen); }, {"Dropout", "-0.1"}));
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec
