// tests/ops/arithmetic_test.cpp: add/sub/mul/div/pow forward values under broadcasting
// against a hand-indexed loop, the scalar forms and operators, and shape errors.
#include <gtest/gtest.h>

#include <cmath>

#include "fec/core.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Shape;
using fec::Tensor;
using fec::Var;

TEST(Arithmetic, BroadcastValuesAgainstHandLoop) {
  fec::Generator g(2);
  const Tensor<double> a = fec::randn<double>({4, 1, 3}, g), b = fec::rand_uniform<double>({2, 1}, g, 0.5, 2);
  const Var<double> va(a), vb(b);
  const auto s = (va + vb).value(), d = (va - vb).value(), m = (va * vb).value(), q = (va / vb).value();
  const auto p = fec::pow(Var<double>(fec::abs(va).value()), vb).value();
  ASSERT_EQ(s.shape(), (Shape{4, 2, 3}));
  for (fec::index_t i = 0; i < 4; ++i)
    for (fec::index_t j = 0; j < 2; ++j)
      for (fec::index_t k = 0; k < 3; ++k) {
        const double x = a.at({i, 0, k}), y = b.at({j, 0});
        EXPECT_EQ(s.at({i, j, k}), x + y);
        EXPECT_EQ(d.at({i, j, k}), x - y);
        EXPECT_EQ(m.at({i, j, k}), x * y);
        EXPECT_EQ(q.at({i, j, k}), x / y);
        EXPECT_NEAR(p.at({i, j, k}), std::pow(std::abs(x), y), 1e-15);
      }
}

TEST(Arithmetic, ScalarShapedAndScalarForms) {
  const Var<double> x(Tensor<double>::from({3}, {1, 2, 4}));
  const Var<double> two(Tensor<double>::scalar(2));
  EXPECT_EQ((x * two).value().to_vector(), (std::vector<double>{2, 4, 8}));
  EXPECT_EQ((two - x).value().to_vector(), (std::vector<double>{1, 0, -2}));
  EXPECT_EQ((x + 1.0).value().to_vector(), (std::vector<double>{2, 3, 5}));
  EXPECT_EQ((1.0 + x).value().to_vector(), (std::vector<double>{2, 3, 5}));
  EXPECT_EQ((x - 1.0).value().to_vector(), (std::vector<double>{0, 1, 3}));
  EXPECT_EQ((1.0 - x).value().to_vector(), (std::vector<double>{0, -1, -3}));
  EXPECT_EQ((x * 3.0).value().to_vector(), (std::vector<double>{3, 6, 12}));
  EXPECT_EQ((3.0 * x).value().to_vector(), (std::vector<double>{3, 6, 12}));
  EXPECT_EQ((x / 2.0).value().to_vector(), (std::vector<double>{0.5, 1, 2}));
  EXPECT_EQ((4.0 / x).value().to_vector(), (std::vector<double>{4, 2, 1}));
  EXPECT_EQ((-x).value().to_vector(), (std::vector<double>{-1, -2, -4}));
  EXPECT_EQ(fec::pow(x, 2.0).value().to_vector(), (std::vector<double>{1, 4, 16}));
  EXPECT_EQ(fec::pow(x, 0.0).value().to_vector(), (std::vector<double>{1, 1, 1}));
}

TEST(Arithmetic, PowGradientEdgeCases) {
  // d/dx x^0 = 0 everywhere (also at 0), d/dx x^2 at 0 = 0.
  Var<double> x = fec::param(Tensor<double>::from({2}, {0.0, 3.0}));
  fec::sum(fec::pow(x, 0.0) + fec::pow(x, 2.0)).backward();
  EXPECT_EQ(x.grad().to_vector(), (std::vector<double>{0.0, 6.0}));
}

TEST(Arithmetic, BroadcastErrorsNameBothShapes) {
  const Var<double> a(Tensor<double>::zeros({2, 3})), b(Tensor<double>::zeros({4}));
  using fec::testing::throws_with;
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::add(a, b); }, {"add()", "[2, 3]", "[4]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::sub(a, b); }, {"sub()", "[2, 3]", "[4]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::mul(b, a); }, {"mul()", "[4]", "[2, 3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::div(a, b); }, {"div()", "[2, 3]", "[4]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::pow(a, b); }, {"pow()", "[2, 3]", "[4]"}));
}

// Bad input loses nothing: a failed op leaves its inputs and their gradients untouched.
TEST(Arithmetic, FailedOpLeavesInputsUnchanged) {
  Var<double> a = fec::param(Tensor<double>::from({2}, {1, 2}));
  fec::sum(a * 2.0).backward();
  const Var<double> b(Tensor<double>::zeros({3}));
  EXPECT_THROW(fec::add(a, b), fec::ShapeError);
  EXPECT_EQ(a.value().to_vector(), (std::vector<double>{1, 2}));
  EXPECT_EQ(a.grad().to_vector(), (std::vector<double>{2, 2}));
}

}  // namespace FEC_TEST_UNIT
