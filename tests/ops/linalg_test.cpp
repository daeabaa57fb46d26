// tests/ops/linalg_test.cpp: matmul (torch.matmul's 1-D and batch rules) and linear
// against a hand triple loop, and their shape errors.
#include <gtest/gtest.h>

#include "fec/core.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::index_t;
using fec::Shape;
using fec::Tensor;
using fec::Var;

/// C[i, j] = sum_k A[i, k] B[k, j] for 2-D tensors.
Tensor<double> naive_mm(const Tensor<double>& a, const Tensor<double>& b) {
  Tensor<double> c = Tensor<double>::zeros({a.size(0), b.size(1)});
  for (index_t i = 0; i < a.size(0); ++i)
    for (index_t j = 0; j < b.size(1); ++j)
      for (index_t k = 0; k < a.size(1); ++k) c.at({i, j}) += a.at({i, k}) * b.at({k, j});
  return c;
}

void expect_near(const Tensor<double>& got, const Tensor<double>& want) {
  ASSERT_EQ(got.shape(), want.shape());
  for (index_t i = 0; i < got.numel(); ++i) EXPECT_NEAR(got[i], want[i], 1e-12) << i;
}

TEST(Matmul, MatchesNaiveLoopIncludingLargerSizes) {
  fec::Generator g(4);
  for (auto [m, k, n] : {std::tuple<index_t, index_t, index_t>{3, 4, 5}, {1, 7, 1}, {37, 65, 19}}) {
    const Tensor<double> a = fec::randn<double>({m, k}, g), b = fec::randn<double>({k, n}, g);
    expect_near(fec::matmul(Var<double>(a), Var<double>(b)).value(), naive_mm(a, b));
  }
}

TEST(Matmul, BatchedAndBroadcastBatchMatchPerMatrixProducts) {
  fec::Generator g(5);
  const Tensor<double> a = fec::randn<double>({2, 1, 3, 4}, g), b = fec::randn<double>({3, 4, 2}, g);
  const auto c = fec::matmul(Var<double>(a), Var<double>(b)).value();
  ASSERT_EQ(c.shape(), (Shape{2, 3, 3, 2}));
  for (index_t i = 0; i < 2; ++i)
    for (index_t j = 0; j < 3; ++j) {
      const Tensor<double> ai = a.select0(i).select0(0).clone(), bj = b.select0(j).clone();
      expect_near(c.select0(i).select0(j).clone(), naive_mm(ai, bj));
    }
}

TEST(Matmul, OneDimensionalRules) {
  const Tensor<double> v = Tensor<double>::from({3}, {1, 2, 3});
  const Tensor<double> m = Tensor<double>::from({3, 2}, {1, 0, 0, 1, 1, 1});
  const Tensor<double> b3 = Tensor<double>::ones({4, 3, 2});
  EXPECT_EQ(fec::matmul(Var<double>(v), Var<double>(v)).shape(), Shape{});
  EXPECT_EQ(fec::matmul(Var<double>(v), Var<double>(v)).item(), 14);
  EXPECT_EQ(fec::matmul(Var<double>(v), Var<double>(m)).value().to_vector(), (std::vector<double>{4, 5}));
  const Tensor<double> mt = Tensor<double>::from({2, 3}, {1, 0, 1, 0, 1, 1});
  EXPECT_EQ(fec::matmul(Var<double>(mt), Var<double>(v)).value().to_vector(), (std::vector<double>{4, 5}));
  EXPECT_EQ(fec::matmul(Var<double>(v), Var<double>(b3)).shape(), (Shape{4, 2}));
  EXPECT_EQ(fec::matmul(Var<double>(b3.reshape({4, 2, 3})), Var<double>(v)).shape(), (Shape{4, 2}));
}

TEST(Matmul, ErrorsNameBothShapes) {
  using fec::testing::throws_with;
  const Var<double> a(Tensor<double>::zeros({2, 3})), b(Tensor<double>::zeros({4, 5}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::matmul(a, b); },
                                           {"matmul(): inner dimensions differ: [2, 3] x [4, 5]"}));
  const Var<double> s(Tensor<double>::scalar(1));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::matmul(s, a); }, {"matmul()", "rank >= 1", "[] x [2, 3]"}));
  const Var<double> x(Tensor<double>::zeros({2, 2, 3})), y(Tensor<double>::zeros({3, 3, 4}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::matmul(x, y); }, {"matmul()", "[2]", "[3]"}));
}

TEST(Linear, MatchesHandFormulaAndTorchLayout) {
  fec::Generator g(6);
  const Tensor<double> x = fec::randn<double>({2, 3, 4}, g), w = fec::randn<double>({5, 4}, g);
  const Tensor<double> b = fec::randn<double>({5}, g);
  const auto y = fec::linear(Var<double>(x), Var<double>(w), Var<double>(b)).value();
  const auto y0 = fec::linear(Var<double>(x), Var<double>(w)).value();
  ASSERT_EQ(y.shape(), (Shape{2, 3, 5}));
  for (index_t i = 0; i < 2; ++i)
    for (index_t r = 0; r < 3; ++r)
      for (index_t o = 0; o < 5; ++o) {
        double acc = 0;
        for (index_t k = 0; k < 4; ++k) acc += x.at({i, r, k}) * w.at({o, k});
        EXPECT_NEAR(y0.at({i, r, o}), acc, 1e-12);
        EXPECT_NEAR(y.at({i, r, o}), acc + b[o], 1e-12);
      }
}

TEST(Linear, ErrorsNameTheShapes) {
  using fec::testing::throws_with;
  const Var<double> x(Tensor<double>::zeros({2, 3})), w(Tensor<double>::zeros({4, 5}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::linear(x, w); }, {"linear()", "[2, 3]", "[4, 5]"}));
  const Var<double> w3(Tensor<double>::zeros({4, 3})), bad_b(Tensor<double>::zeros({3}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::linear(x, w3, bad_b); }, {"linear()", "bias", "[4]", "[3]"}));
  const Var<double> w1(Tensor<double>::zeros({3}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::linear(x, w1); }, {"linear()", "[out, in]", "[3]"}));
}

}  // namespace FEC_TEST_UNIT
