// tests/ops/reduce_test.cpp: sum, mean, var and max of fec/ops/reduce.hpp against hand
// loops and a two-pass variance in double; keepdim shapes; max's first-maximum gradient.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "fec/core.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Shape;
using fec::Tensor;
using fec::Var;

TEST(Reduce, SumAndMeanOverDimsAgainstLoops) {
  fec::Generator g(3);
  const Tensor<double> x = fec::randn<double>({2, 3, 4}, g);
  const Var<double> v(x);
  const auto s02 = fec::sum(v, {0, 2}, true).value();
  EXPECT_EQ(s02.shape(), (Shape{1, 3, 1}));
  const auto m1 = fec::mean(v, {-2}).value();
  EXPECT_EQ(m1.shape(), (Shape{2, 4}));
  for (fec::index_t j = 0; j < 3; ++j) {
    double acc = 0;
    for (fec::index_t i = 0; i < 2; ++i)
      for (fec::index_t k = 0; k < 4; ++k) acc += x.at({i, j, k});
    EXPECT_NEAR(s02.at({0, j, 0}), acc, 1e-14);
  }
  for (fec::index_t i = 0; i < 2; ++i)
    for (fec::index_t k = 0; k < 4; ++k) {
      double acc = 0;
      for (fec::index_t j = 0; j < 3; ++j) acc += x.at({i, j, k});
      EXPECT_NEAR(m1.at({i, k}), acc / 3, 1e-14);
    }
  double total = 0;
  for (double e : x.span()) total += e;
  EXPECT_NEAR(fec::sum(v).item(), total, 1e-13);
  EXPECT_EQ(fec::sum(v).shape(), Shape{});
  EXPECT_EQ(fec::sum(v, {}, true).shape(), (Shape{1, 1, 1}));
  EXPECT_NEAR(fec::mean(v).item(), total / 24, 1e-14);
}

// Variance in float over values with a large common offset, against a two-pass formula in
// double: a one-pass E[x^2] - E[x]^2 in float would lose every digit here.
TEST(Reduce, VarMatchesTwoPassInDouble) {
  fec::Generator g(8);
  const Tensor<double> xd = fec::randn<double>({6, 50}, g, 1000.0, 0.5);
  const Var<float> x(xd.to<float>());
  for (fec::index_t correction : {0, 1}) {
    const auto vr = fec::var(x, {1}, correction).value();
    ASSERT_EQ(vr.shape(), (Shape{6}));
    for (fec::index_t r = 0; r < 6; ++r) {
      double m = 0, ss = 0;
      for (fec::index_t c = 0; c < 50; ++c) m += double(x.value().at({r, c}));
      m /= 50;
      for (fec::index_t c = 0; c < 50; ++c) ss += std::pow(double(x.value().at({r, c})) - m, 2);
      EXPECT_NEAR(vr[r], ss / double(50 - correction), 1e-3 * ss / 50) << "row " << r;
    }
  }
  // Over all elements and keepdim.
  const Var<double> y(xd);
  double m = 0, ss = 0;
  for (double e : xd.span()) m += e;
  m /= double(xd.numel());
  for (double e : xd.span()) ss += (e - m) * (e - m);
  EXPECT_NEAR(fec::var(y).item(), ss / double(xd.numel() - 1), 1e-12);
  EXPECT_EQ(fec::var(y, {0, 1}, 0, true).shape(), (Shape{1, 1}));
  EXPECT_NEAR(fec::var(y, {0, 1}, 0, true).item(), ss / double(xd.numel()), 1e-12);
}

TEST(Reduce, MaxValuesArgmaxAndFirstMaximumGradient) {
  const Tensor<double> x = Tensor<double>::from({2, 4}, {1, 5, 5, 2, 7, 0, 7, 7});
  Var<double> p = fec::param(x);
  const Var<double> m = fec::max(p, 1);
  EXPECT_EQ(m.value().to_vector(), (std::vector<double>{5, 7}));
  EXPECT_EQ(fec::argmax(x, -1), (std::vector<fec::index_t>{1, 0}));
  fec::sum(m).backward();
  // Ties: the whole gradient goes to the first maximum, as torch.max(dim) does.
  EXPECT_EQ(p.grad().to_vector(), (std::vector<double>{0, 1, 0, 0, 1, 0, 0, 0}));
  EXPECT_EQ(fec::max(p, 0, true).shape(), (Shape{1, 4}));
  EXPECT_EQ(fec::max(p).item(), 7);
}

TEST(Reduce, MaxPropagatesNaN) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const Var<double> x(Tensor<double>::from({2, 3}, {1, nan, 3, 4, 5, 6}));
  const auto m = fec::max(x, 1).value();
  EXPECT_TRUE(std::isnan(m[0]));
  EXPECT_EQ(m[1], 6);
}

TEST(Reduce, ErrorsNameTheCallAndShape) {
  const Var<double> x(Tensor<double>::zeros({2, 3}));
  using fec::testing::throws_with;
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::sum(x, {1, -1}); }, {"sum()", "twice", "[2, 3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::mean(x, {2}); }, {"mean()", "dimension 2", "rank-2"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::var(x, {-3}); }, {"var()", "-3"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::max(x, 5); }, {"max()", "5"}));
  const Var<double> empty(Tensor<double>::zeros({0, 3}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::max(empty, 0); }, {"max()", "[0, 3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::max(empty); }, {"max()", "[0, 3]"}));
}

TEST(Reduce, LogsumexpIsStableAndMatchesTheDirectFormula) {
  fec::Generator g(8);
  const Tensor<double> x = fec::randn<double>({3, 4, 2}, g);
  const Var<double> v(x);
  const Tensor<double> r = fec::logsumexp(v, 1).value();
  ASSERT_EQ(r.shape(), (Shape{3, 2}));
  for (int o = 0; o < 3; ++o)
    for (int i = 0; i < 2; ++i) {
      double s = 0;
      for (int k = 0; k < 4; ++k) s += std::exp(x.at({o, k, i}));
      EXPECT_NEAR(r.at({o, i}), std::log(s), 1e-14);
    }
  EXPECT_EQ(fec::logsumexp(v, -1, true).shape(), (Shape{3, 4, 1}));
  // Values whose exp overflows (1000) or underflows (-1000) in double.
  const Var<double> big(Tensor<double>::from({2, 2}, {1000, 1000, -1000, -1000 + std::log(3.0)}));
  const Tensor<double> b = fec::logsumexp(big, 1).value();
  EXPECT_NEAR(b[0], 1000 + std::log(2.0), 1e-12);
  EXPECT_NEAR(b[1], -1000 + std::log(4.0), 1e-12);
  // Infinite rows as torch: all -inf gives -inf, a +inf gives +inf; NaN propagates.
  const double inf = std::numeric_limits<double>::infinity(), nan = std::numeric_limits<double>::quiet_NaN();
  const Tensor<double> s =
      fec::logsumexp(Var<double>(Tensor<double>::from({3, 2}, {-inf, -inf, 1, inf, nan, 0})), 1).value();
  EXPECT_EQ(s[0], -inf);
  EXPECT_EQ(s[1], inf);
  EXPECT_TRUE(std::isnan(s[2]));
  // An empty reduced dimension gives -inf (the log of an empty sum), as torch does.
  const Tensor<double> e = fec::logsumexp(Var<double>(Tensor<double>::zeros({0, 3})), 0).value();
  ASSERT_EQ(e.shape(), (Shape{3}));
  EXPECT_EQ(e[0], -inf);
}

TEST(Reduce, LogsumexpGradientIsSoftmax) {
  fec::Generator g(9);
  const Var<double> p = fec::param(fec::randn<double>({2, 5}, g));
  fec::sum(fec::logsumexp(p, 1)).backward();
  const Tensor<double> sm = fec::softmax(Var<double>(p.value()), 1).value();
  for (fec::index_t i = 0; i < 10; ++i) EXPECT_NEAR(p.grad()[i], sm[i], 1e-15);
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>([&] { fec::logsumexp(p, 2); }, {"logsumexp()", "2"}));
}

}  // namespace FEC_TEST_UNIT
