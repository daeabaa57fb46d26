// tests/ops/softmax_test.cpp: softmax and log_softmax identities (rows sum to 1,
// log_softmax = log(softmax), shift invariance) and overflow safety.
#include <gtest/gtest.h>

#include <cmath>

#include "fec/core.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Tensor;
using fec::Var;

TEST(Softmax, SumsToOneAlongTheDimAndMatchesLogSoftmax) {
  fec::Generator g(21);
  const Var<double> x(fec::randn<double>({3, 4, 5}, g, 0.0, 3.0));
  for (fec::index_t dim : {0, 1, 2, -1}) {
    const auto s = fec::softmax(x, dim).value();
    const auto ls = fec::log_softmax(x, dim).value();
    const auto sums = fec::sum(Var<double>(s), {dim}).value();
    for (double v : sums.span()) EXPECT_NEAR(v, 1.0, 1e-14) << "dim " << dim;
    for (fec::index_t i = 0; i < s.numel(); ++i) {
      EXPECT_GT(s[i], 0.0);
      EXPECT_NEAR(ls[i], std::log(s[i]), 1e-13);
    }
  }
}

TEST(Softmax, HandValuesAndShiftInvariance) {
  const Var<double> x(Tensor<double>::from({1, 3}, {1.0, 2.0, 3.0}));
  const double z = std::exp(1.0) + std::exp(2.0) + std::exp(3.0);
  const auto s = fec::softmax(x, 1).value();
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(s[i], std::exp(1.0 + i) / z, 1e-15);
  const auto shifted = fec::softmax(x + 500.0, 1).value();
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(shifted[i], s[i], 1e-15);
}

TEST(Softmax, NoOverflowOnLargeLogits) {
  const Var<float> x(Tensor<float>::from({2, 2}, {1000.f, 0.f, -1000.f, -999.f}));
  const auto s = fec::softmax(x, -1).value();
  const auto ls = fec::log_softmax(x, -1).value();
  EXPECT_FLOAT_EQ(s[0], 1.f);
  EXPECT_FLOAT_EQ(s[1], 0.f);
  EXPECT_NEAR(ls[1], -1000.f, 1e-3);
  EXPECT_NEAR(ls[3], -std::log1p(std::exp(-1.f)), 1e-6);
  for (float v : ls.span()) EXPECT_TRUE(std::isfinite(v));
}

TEST(Softmax, DimOutOfRangeThrows) {
  const Var<double> x(Tensor<double>::zeros({2, 3}));
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>([&] { fec::softmax(x, 2); }, {"softmax()", "2"}));
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>([&] { fec::log_softmax(x, -3); }, {"log_softmax()", "-3"}));
}

}  // namespace FEC_TEST_UNIT
