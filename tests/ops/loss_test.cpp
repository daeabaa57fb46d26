// tests/ops/loss_test.cpp: the losses of fec/ops/loss.hpp on hand-computed values:
// smooth_l1 at its beta boundary, bce_with_logits on +-100 logits against the log1p form,
// gaussian_nll's per-row variance and eps clamp, and the argument errors.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "fec/core.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Reduction;
using fec::Tensor;
using fec::Var;

TEST(Loss, MseReductions) {
  const Var<double> x(Tensor<double>::from({2, 2}, {1, 2, 3, 4})), y(Tensor<double>::from({2, 2}, {0, 2, 5, 4}));
  EXPECT_DOUBLE_EQ(fec::mse_loss(x, y).item(), (1.0 + 0 + 4 + 0) / 4);
  EXPECT_DOUBLE_EQ(fec::mse_loss(x, y, Reduction::sum).item(), 5.0);
  EXPECT_EQ(fec::mse_loss(x, y, Reduction::none).value().to_vector(), (std::vector<double>{1, 0, 4, 0}));
}

TEST(Loss, SmoothL1AtTheBetaBoundary) {
  const double beta = 0.5;
  // d = input - target: inside (0.25), exactly at +-beta, outside (2).
  Var<double> x = fec::param(Tensor<double>::from({4}, {0.25, 0.5, -0.5, 2.0}));
  const Var<double> t(Tensor<double>::zeros({4}));
  const Var<double> l = fec::smooth_l1_loss(x, t, Reduction::none, beta);
  EXPECT_EQ(l.value().to_vector(), (std::vector<double>{0.5 * 0.0625 / beta, 0.25, 0.25, 2.0 - 0.25}));
  fec::sum(l).backward();
  // The derivative is continuous at |d| = beta (d / beta = sign(d) = +-1).
  EXPECT_EQ(x.grad().to_vector(), (std::vector<double>{0.5, 1.0, -1.0, 1.0}));
  // beta = 0 is the L1 loss.
  EXPECT_DOUBLE_EQ(fec::smooth_l1_loss(Var<double>(x.value()), t, Reduction::sum, 0.0).item(), 3.25);
}

TEST(Loss, BceWithLogitsLargeLogitsStayFiniteAndMatchLog1p) {
  const std::vector<double> logits{100, -100, 100, -100, 3, -2};
  const std::vector<double> targets{1, 1, 0, 0, 0.3, 0.8};
  for (bool as_float : {false, true}) {
    SCOPED_TRACE(as_float ? "float" : "double");
    auto check = [&]<class T>(T) {
      Var<T> x = fec::param(Tensor<double>::from({6}, logits).to<T>());
      const Var<T> y(Tensor<double>::from({6}, targets).to<T>());
      const Var<T> l = fec::binary_cross_entropy_with_logits(x, y, Reduction::none);
      for (int i = 0; i < 6; ++i) {
        const double xi = logits[i], yi = targets[i];
        const double want = std::max(xi, 0.0) - xi * yi + std::log1p(std::exp(-std::abs(xi)));
        EXPECT_TRUE(std::isfinite(l.value()[i]));
        EXPECT_NEAR(l.value()[i], want, (as_float ? 1e-5 : 1e-13) * std::max(1.0, want)) << i;
      }
      fec::sum(l).backward();
      for (int i = 0; i < 6; ++i)  // d/dx = sigmoid(x) - y
        EXPECT_NEAR(x.grad()[i], 1 / (1 + std::exp(-logits[i])) - targets[i], as_float ? 1e-6 : 1e-14) << i;
    };
    if (as_float) check(float{});
    else check(double{});
  }
}

TEST(Loss, BceWithLogitsPosWeight) {
  // -[p y log s(x) + (1 - y) log(1 - s(x))] with p broadcast over rows.
  const Var<double> x(Tensor<double>::from({2, 2}, {0.5, -1, 2, 0})), y(Tensor<double>::from({2, 2}, {1, 0, 0.5, 1}));
  const Var<double> p(Tensor<double>::from({2}, {3, 0.5}));
  const auto l = fec::binary_cross_entropy_with_logits(x, y, Reduction::none, &p).value();
  for (int i = 0; i < 4; ++i) {
    const double xi = x.value()[i], yi = y.value()[i], pi = p.value()[i % 2];
    const double s = 1 / (1 + std::exp(-xi));
    EXPECT_NEAR(l[i], -(pi * yi * std::log(s) + (1 - yi) * std::log(1 - s)), 1e-14) << i;
  }
}

TEST(Loss, GaussianNllPerRowVarianceInBothSpellings) {
  // input [3, 3] and var [3]: torch reads var as one variance per row (not per column).
  const Var<double> x(Tensor<double>::from({3, 3}, {1, 2, 3, 4, 5, 6, 7, 8, 9}));
  const Var<double> t(Tensor<double>::zeros({3, 3}));
  const Var<double> v(Tensor<double>::from({3}, {0.5, 1, 2}));
  const auto row = fec::gaussian_nll_loss(x, t, v, true, 1e-6, Reduction::none).value();
  const auto col = fec::gaussian_nll_loss(x, t, fec::reshape(v, {3, 1}), true, 1e-6, Reduction::none).value();
  ASSERT_EQ(row.shape(), (fec::Shape{3, 3}));
  for (fec::index_t r = 0; r < 3; ++r)
    for (fec::index_t c = 0; c < 3; ++c) {
      const double var = v.value()[r], d = x.value().at({r, c});
      const double want = 0.5 * (std::log(var) + d * d / var) + 0.5 * std::log(2 * std::numbers::pi);
      EXPECT_NEAR(row.at({r, c}), want, 1e-13);
      EXPECT_EQ(col.at({r, c}), row.at({r, c}));
    }
}

TEST(Loss, GaussianNllClampsVarianceAtEpsButKeepsItsGradient) {
  const double eps = 1e-3;
  const Var<double> x(Tensor<double>::from({2}, {0.1, 0.2})), t(Tensor<double>::zeros({2}));
  Var<double> v = fec::param(Tensor<double>::from({2}, {0.0, 1.0}));
  const Var<double> l = fec::gaussian_nll_loss(x, t, v, false, eps, Reduction::sum);
  EXPECT_NEAR(l.item(), 0.5 * (std::log(eps) + 0.01 / eps) + 0.5 * (0.0 + 0.04), 1e-12);
  l.backward();
  // d/dv 0.5 (log v + d^2 / v) evaluated at the clamped value flows to v (torch's rule).
  EXPECT_NEAR(v.grad()[0], 0.5 * (1 / eps - 0.01 / (eps * eps)), 1e-9);
  EXPECT_NEAR(v.grad()[1], 0.5 * (1 - 0.04), 1e-12);
}

TEST(Loss, ArgumentErrors) {
  using fec::testing::throws_with;
  const Var<double> a(Tensor<double>::zeros({2, 3})), b(Tensor<double>::zeros({3, 2}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::mse_loss(a, b); }, {"mse_loss()", "[2, 3]", "[3, 2]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::smooth_l1_loss(a, b); }, {"smooth_l1_loss()", "[2, 3]", "[3, 2]"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::smooth_l1_loss(a, a, Reduction::mean, -1.0); },
                                           {"smooth_l1_loss()", "beta", "-1"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::binary_cross_entropy_with_logits(a, b); },
                                           {"binary_cross_entropy_with_logits()", "[2, 3]", "[3, 2]"}));
  const Var<double> neg(Tensor<double>::full({2, 3}, -0.5)), bad(Tensor<double>::ones({2, 2}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::gaussian_nll_loss(a, a, neg); },
                                           {"gaussian_nll_loss()", "negative", "-0.5"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::gaussian_nll_loss(a, a, bad); },
                                           {"gaussian_nll_loss()", "[2, 2]", "[2, 3]"}));
}

}  // namespace FEC_TEST_UNIT
