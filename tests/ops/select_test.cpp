// tests/ops/select_test.cpp: minimum, maximum and where of fec/ops/select.hpp: values with
// broadcasting, torch's gradient rules (ties split half and half; NaN propagates and sends
// the gradient to both inputs; where sends it to the chosen side), the boolean-mask form and
// the errors. Gradient checks and torch parity are rows of op_table.hpp.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "fec/core.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Shape;
using fec::Tensor;
using fec::Var;
using Vec = std::vector<double>;
using fec::testing::throws_with;

TEST(Select, MaximumMinimumValuesAndTieGradients) {
  const Var<double> a = fec::param(Tensor<double>::from({3}, {1, 2, 3}));
  const Var<double> b = fec::param(Tensor<double>::from({3}, {1, 1, 4}));
  const Var<double> hi = fec::maximum(a, b);
  EXPECT_EQ(hi.value().to_vector(), (Vec{1, 2, 4}));
  fec::sum(hi).backward();
  EXPECT_EQ(a.grad().to_vector(), (Vec{0.5, 1, 0}));  // torch 1.13: half and half on a tie
  EXPECT_EQ(b.grad().to_vector(), (Vec{0.5, 0, 1}));
  const Var<double> c = fec::param(a.value().clone()), d = fec::param(b.value().clone());
  const Var<double> lo = fec::minimum(c, d);
  EXPECT_EQ(lo.value().to_vector(), (Vec{1, 1, 3}));
  fec::sum(lo).backward();
  EXPECT_EQ(c.grad().to_vector(), (Vec{0.5, 0, 1}));
  EXPECT_EQ(d.grad().to_vector(), (Vec{0.5, 1, 0}));
}

TEST(Select, MaximumBroadcastsAndSumsTheGradientBack) {
  const Var<double> a = fec::param(Tensor<double>::from({2, 2}, {1, 5, 2, 5}));
  const Var<double> b = fec::param(Tensor<double>::scalar(2));
  const Var<double> m = fec::maximum(a, b);
  EXPECT_EQ(m.shape(), (Shape{2, 2}));
  EXPECT_EQ(m.value().to_vector(), (Vec{2, 5, 2, 5}));
  fec::sum(m).backward();
  EXPECT_EQ(a.grad().to_vector(), (Vec{0, 1, 0.5, 1}));
  EXPECT_EQ(b.grad().item(), 1.5);  // 1 (wins) + 0.5 (tie)
}

TEST(Select, NaNPropagatesAndSendsTheGradientToBoth) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  Var<double> a = fec::param(Tensor<double>::from({2}, {nan, 1}));
  Var<double> b = fec::param(Tensor<double>::from({2}, {0, nan}));
  for (bool larger : {true, false}) {
    a.zero_grad();
    b.zero_grad();
    const Var<double> m = larger ? fec::maximum(a, b) : fec::minimum(a, b);
    EXPECT_TRUE(std::isnan(m.value()[0]) && std::isnan(m.value()[1]));
    fec::sum(m).backward();
    EXPECT_EQ(a.grad().to_vector(), (Vec{1, 1}));  // torch's rule: neither side compares smaller
    EXPECT_EQ(b.grad().to_vector(), (Vec{1, 1}));
  }
}

TEST(Select, WhereWithATensorConditionBroadcasts) {
  const Tensor<double> cond = Tensor<double>::from({2, 1}, {1, 0});
  const Var<double> a = fec::param(Tensor<double>::from({3}, {1, 2, 3}));
  const Var<double> b = fec::param(Tensor<double>::scalar(-1));
  const Var<double> w = fec::where(cond, a, b);
  EXPECT_EQ(w.shape(), (Shape{2, 3}));
  EXPECT_EQ(w.value().to_vector(), (Vec{1, 2, 3, -1, -1, -1}));
  fec::sum(w * 2.0).backward();
  EXPECT_EQ(a.grad().to_vector(), (Vec{2, 2, 2}));
  EXPECT_EQ(b.grad().item(), 6);
  // The condition is copied: changing it afterwards changes neither value nor gradient.
  Tensor<double> c2 = Tensor<double>::from({3}, {0, 1, 0});
  const Var<double> a2 = fec::param(Tensor<double>::ones({3})), b2 = fec::param(Tensor<double>::zeros({3}));
  const Var<double> w2 = fec::where(c2, a2, b2);
  c2.fill_(1);
  fec::sum(w2).backward();
  EXPECT_EQ(a2.grad().to_vector(), (Vec{0, 1, 0}));
  EXPECT_EQ(b2.grad().to_vector(), (Vec{1, 0, 1}));
}

TEST(Select, WhereWithABoolMask) {
  const Var<double> a = fec::param(Tensor<double>::from({2, 2}, {1, 2, 3, 4}));
  const Var<double> b = fec::param(Tensor<double>::from({2}, {10, 20}));
  const Var<double> w = fec::where({true, false, false, true}, a, b);
  EXPECT_EQ(w.value().to_vector(), (Vec{1, 20, 10, 4}));
  fec::sum(w).backward();
  EXPECT_EQ(a.grad().to_vector(), (Vec{1, 0, 0, 1}));
  EXPECT_EQ(b.grad().to_vector(), (Vec{1, 1}));
}

TEST(Select, ErrorsNameTheCallAndTheShapes) {
  const Var<double> a(Tensor<double>::zeros({2, 3})), b(Tensor<double>::zeros({4}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::maximum(a, b); }, {"maximum()", "[2, 3]", "[4]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::minimum(a, b); }, {"minimum()", "[2, 3]", "[4]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::where(Tensor<double>::ones({3}), a, b); },
                                           {"where()", "[2, 3]", "[4]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::where(Tensor<double>::ones({2}), a, a); },
                                           {"where()", "[2]", "[2, 3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::where({true, false}, a, a); },
                                           {"where()", "mask of 2 values", "[2, 3]", "6 elements"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::where(Tensor<double>(), a, a); }, {"where()", "undefined"}));
}

TEST(Select, NoGradRecordsNothing) {
  const Var<double> a = fec::param(Tensor<double>::ones({2})), b = fec::param(Tensor<double>::zeros({2}));
  fec::NoGradGuard ng;
  EXPECT_TRUE(fec::maximum(a, b).is_leaf());
  EXPECT_TRUE(fec::where(Tensor<double>::ones({2}), a, b).is_leaf());
}

}  // namespace FEC_TEST_UNIT
