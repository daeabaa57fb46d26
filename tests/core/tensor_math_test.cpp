// tests/core/tensor_math_test.cpp: graph-free Tensor arithmetic of fec/core/tensor_math.hpp:
// operators against hand loops with every broadcasting pattern and scalars on either side,
// in-place operators writing into the shared buffer (and refusing a shape change), aliasing,
// the element-wise functions and the number reductions, and the errors.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "fec/core.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::index_t;
using fec::Shape;
using fec::Tensor;
using fec::testing::throws_with;
using Vec = std::vector<double>;

/// x[i, j, k] for a rank-3 broadcast read: size-1 (or missing leading) dims read index 0.
double bread(const Tensor<double>& t, index_t i, index_t j, index_t k) {
  const Shape& s = t.shape();
  const index_t lead = 3 - static_cast<index_t>(s.size());
  index_t idx[3] = {i, j, k}, flat = 0;
  for (index_t d = 0; d < static_cast<index_t>(s.size()); ++d) {
    const index_t v = s[d] == 1 ? 0 : idx[lead + d];
    flat = flat * s[d] + v;
  }
  return t[flat];
}

TEST(TensorMath, BinaryOperatorsBroadcastLikeNumPy) {
  fec::Generator g(1);
  const std::vector<std::pair<Shape, Shape>> cases = {
      {{2, 3, 4}, {2, 3, 4}}, {{2, 3, 4}, {4}}, {{2, 1, 4}, {3, 1}}, {{1, 3, 1}, {2, 1, 4}}, {{2, 3, 4}, {}}};
  for (const auto& [sa, sb] : cases) {
    const Tensor<double> a = fec::randn<double>(sa, g);
    const Tensor<double> b = fec::rand_uniform<double>(sb, g, 0.5, 2.0);
    const Tensor<double> sum = a + b, diff = a - b, prod = a * b, quot = a / b, rdiff = b - a;
    ASSERT_EQ(sum.shape(), (Shape{2, 3, 4})) << fec::to_string(sa) << " " << fec::to_string(sb);
    for (index_t i = 0; i < 2; ++i)
      for (index_t j = 0; j < 3; ++j)
        for (index_t k = 0; k < 4; ++k) {
          const double x = bread(a, i, j, k), y = bread(b, i, j, k);
          const index_t o = (i * 3 + j) * 4 + k;
          EXPECT_EQ(sum[o], x + y);
          EXPECT_EQ(diff[o], x - y);
          EXPECT_EQ(prod[o], x * y);
          EXPECT_EQ(quot[o], x / y);
          EXPECT_EQ(rdiff[o], y - x);
        }
  }
}

TEST(TensorMath, ScalarsOnEitherSideAndUnaryMinus) {
  const Tensor<float> t = Tensor<float>::from({3}, {1, 2, 4});
  using V = std::vector<float>;
  EXPECT_EQ((t + 1.f).to_vector(), (V{2, 3, 5}));
  EXPECT_EQ((1.f + t).to_vector(), (V{2, 3, 5}));
  EXPECT_EQ((t - 1.f).to_vector(), (V{0, 1, 3}));
  EXPECT_EQ((1.f - t).to_vector(), (V{0, -1, -3}));
  EXPECT_EQ((t * 2).to_vector(), (V{2, 4, 8}));  // an int converts to the element type
  EXPECT_EQ((0.5 * t).to_vector(), (V{0.5f, 1, 2}));
  EXPECT_EQ((t / 2.f).to_vector(), (V{0.5f, 1, 2}));
  EXPECT_EQ((4.f / t).to_vector(), (V{4, 2, 1}));
  EXPECT_EQ((-t).to_vector(), (V{-1, -2, -4}));
  EXPECT_EQ(t.to_vector(), (V{1, 2, 4}));  // none of them touched the operand
}

TEST(TensorMath, CompoundOperatorsWriteInPlaceThroughEveryHandle) {
  Tensor<double> a = Tensor<double>::from({2, 3}, {1, 2, 3, 4, 5, 6});
  const Tensor<double> handle = a;  // shares the buffer
  const double* before = a.data();
  a += Tensor<double>::from({3}, {10, 20, 30});
  EXPECT_EQ(a.data(), before);
  EXPECT_EQ(handle.to_vector(), (Vec{11, 22, 33, 14, 25, 36}));
  a -= Tensor<double>::from({2, 1}, {1, 4});
  EXPECT_EQ(a.to_vector(), (Vec{10, 21, 32, 10, 21, 32}));
  a *= Tensor<double>::scalar(2);
  a /= Tensor<double>::from({2, 3}, {2, 3, 4, 5, 6, 8});
  EXPECT_EQ(a.to_vector(), (Vec{10, 14, 16, 4, 7, 8}));
  (a += 1.0) *= 0.5;  // chained, returns the same tensor
  EXPECT_EQ(a.to_vector(), (Vec{5.5, 7.5, 8.5, 2.5, 4, 4.5}));
  a -= 0.5;
  a /= 2.0;
  EXPECT_EQ(handle.to_vector(), (Vec{2.5, 3.5, 4, 1, 1.75, 2}));
  EXPECT_EQ(a.data(), before);
}

TEST(TensorMath, CompoundOperatorsRefuseToChangeTheShape) {
  Tensor<double> a = Tensor<double>::ones({3});
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a += Tensor<double>::ones({2, 3}); },
                                           {"operator+=(Tensor, Tensor)", "[2, 3]", "[3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a *= Tensor<double>::ones({4}); },
                                           {"operator*=(Tensor, Tensor)", "[3]", "[4]"}));
  EXPECT_EQ(a.to_vector(), Vec(3, 1.0));  // a failed call leaves the tensor as it was
}

TEST(TensorMath, InPlaceWithAnAliasedRightSide) {
  // b is a view of a's first row, broadcast over a's rows: it must be read before a changes.
  Tensor<double> a = Tensor<double>::from({2, 2}, {1, 2, 3, 4});
  const Tensor<double> row0 = a.narrow0(0, 1);
  a += row0;
  EXPECT_EQ(a.to_vector(), (Vec{2, 4, 4, 6}));
  a *= a;  // the same elements in the same order
  EXPECT_EQ(a.to_vector(), (Vec{4, 16, 16, 36}));
}

TEST(TensorMath, ElementwiseFunctionsAndMap) {
  const Tensor<double> t = Tensor<double>::from({4}, {-2, 0.25, 1, 4});
  const Tensor<double> p = fec::abs(t);
  EXPECT_EQ(p.to_vector(), (Vec{2, 0.25, 1, 4}));
  EXPECT_EQ(fec::sqrt(p).to_vector(), (Vec{std::sqrt(2.0), 0.5, 1, 2}));
  EXPECT_EQ(fec::exp(t).to_vector(), (Vec{std::exp(-2.0), std::exp(0.25), std::exp(1.0), std::exp(4.0)}));
  EXPECT_EQ(fec::log(p).to_vector(), (Vec{std::log(2.0), std::log(0.25), 0, std::log(4.0)}));
  EXPECT_EQ(fec::square(t).to_vector(), (Vec{4, 0.0625, 1, 16}));
  EXPECT_EQ(fec::pow(p, 0.5).to_vector(), fec::sqrt(p).to_vector());
  EXPECT_EQ(fec::clamp(t, -1.0, 1.0).to_vector(), (Vec{-1, 0.25, 1, 1}));
  EXPECT_EQ(fec::map(t, [](double x) { return 3 * x + 1; }).to_vector(), (Vec{-5, 1.75, 4, 13}));
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_TRUE(std::isnan(fec::clamp(Tensor<double>::scalar(nan), 0.0, 1.0).item()));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::clamp(t, 1.0, -1.0); }, {"clamp(Tensor)", "1", "-1"}));
  // No graph anywhere: these are plain tensors, whatever the grad mode.
  const fec::Var<double> v = fec::param(Tensor<double>::ones({2}));
  const Tensor<double> r = v.value() * 2.0 + 1.0;
  EXPECT_EQ(r.to_vector(), (Vec{3, 3}));
  EXPECT_FALSE(r.shares_storage_with(v.value()));
}

TEST(TensorMath, NumberReductions) {
  const Tensor<float> t = Tensor<float>::from({2, 3}, {3, -1, 2, 7, 0, -4});
  EXPECT_EQ(fec::sum(t), 7.f);
  EXPECT_NEAR(fec::mean(t), 7.f / 6.f, 1e-7);
  EXPECT_EQ(fec::max(t), 7.f);
  EXPECT_EQ(fec::min(t), -4.f);
  EXPECT_EQ(fec::sum(Tensor<float>::zeros({0})), 0.f);
  EXPECT_TRUE(std::isnan(fec::mean(Tensor<float>::zeros({0, 2}))));  // torch.mean's answer
  // Accumulated in double: a million 0.1f add up to 1e5 within float rounding of the result.
  EXPECT_NEAR(fec::sum(Tensor<float>::full({1000000}, 0.1f)), 100000.f, 1.f);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const Tensor<float> with_nan = Tensor<float>::from({3}, {1, nan, 5});
  EXPECT_TRUE(std::isnan(fec::max(with_nan)));
  EXPECT_TRUE(std::isnan(fec::min(with_nan)));
  EXPECT_TRUE(throws_with<fec::ShapeError>([] { fec::max(Tensor<float>::zeros({0, 3})); }, {"max(Tensor)", "[0, 3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([] { fec::min(Tensor<float>::zeros({0})); }, {"min(Tensor)", "[0]"}));
}

TEST(TensorMath, ErrorsNameTheCallAndBothShapes) {
  const Tensor<double> a = Tensor<double>::ones({2, 3}), b = Tensor<double>::ones({4});
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { (void)(a + b); }, {"operator+(Tensor, Tensor)", "[2, 3]", "[4]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { (void)(a - b); }, {"operator-(Tensor, Tensor)", "[2, 3]", "[4]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { (void)(a * b); }, {"operator*(Tensor, Tensor)", "[2, 3]", "[4]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { (void)(a / b); }, {"operator/(Tensor, Tensor)", "[2, 3]", "[4]"}));
  const Tensor<double> u;
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { (void)(u + a); }, {"operator+(Tensor, Tensor)", "left", "undefined"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { (void)(a * u); }, {"operator*(Tensor, Tensor)", "right", "undefined"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { (void)(u * 2.0); }, {"operator*(Tensor, scalar)", "undefined"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { (void)(-u); }, {"operator-(Tensor)", "undefined"}));
  Tensor<double> v;
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { v += 1.0; }, {"operator+=(Tensor, scalar)", "undefined"}));
  Tensor<double> w = a.clone();
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { w -= u; }, {"operator-=(Tensor, Tensor)", "right", "undefined"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::sqrt(u); }, {"sqrt(Tensor)", "undefined"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::map(u, [](double x) { return x; }); }, {"map()", "undefined"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::sum(u); }, {"sum(Tensor)", "undefined"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::max(u); }, {"max(Tensor)", "undefined"}));
}

TEST(TensorMath, InPlaceOperatorsBumpTheVersionSoBackwardRefusesStaleValues) {
  Tensor<double> t = Tensor<double>::from({2}, {1, 2});
  for (int op = 0; op < 8; ++op) {
    const auto before = t.version();
    switch (op) {
      case 0: t += 1.0; break;
      case 1: t -= 1.0; break;
      case 2: t *= 2.0; break;
      case 3: t /= 2.0; break;
      case 4: t += Tensor<double>::ones({2}); break;
      case 5: t -= Tensor<double>::ones({1}); break;
      case 6: t *= Tensor<double>::scalar(1); break;
      default: t /= Tensor<double>::ones({2}); break;
    }
    EXPECT_NE(t.version(), before) << "operator " << op;
  }
  // A graph saved x's value; an in-place write through another handle makes backward throw.
  const fec::Var<double> x = fec::param(Tensor<double>::from({2}, {1, 2}));
  const fec::Var<double> y = fec::sum(x * x);
  Tensor<double> handle = x.value();
  handle *= 3.0;
  EXPECT_THROW(y.backward(), fec::Error);
  // Out-of-place operators leave the version alone.
  const auto v = t.version();
  const Tensor<double> r = t * 2.0 + t;
  EXPECT_EQ(t.version(), v);
  EXPECT_EQ(r.to_vector(), (Vec{3 * t[0], 3 * t[1]}));
}

}  // namespace FEC_TEST_UNIT
