// Tests for fec/nn/init.hpp: fans and gains as torch computes them, the bounds and
// variances of kaiming / xavier draws, orthogonal_ giving Q^T Q = I (or Q Q^T = I for wide
// matrices), constants, and the same seed giving the same values.
#include <gtest/gtest.h>

#include <cmath>

#include "fec/core.hpp"
#include "fec/nn/init.hpp"
#include "fec/nn/linear.hpp"

namespace fec {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using nn::init::FanMode;
using nn::init::Nonlinearity;

struct Moments {
  double mean, var, max_abs;
};
Moments moments(const Tensor<double>& t) {
  double s = 0, ss = 0, m = 0;
  for (double v : t.span()) {
    s += v;
    ss += v * v;
    m = std::max(m, std::abs(v));
  }
  const double n = static_cast<double>(t.numel());
  return {s / n, ss / n - (s / n) * (s / n), m};
}

TEST(Init, FansAndGainsAreTorchs) {
  const auto [fi, fo] = nn::init::fan_in_and_fan_out(Tensor<float>::empty({16, 8, 3, 3}));
  EXPECT_EQ(fi, 8 * 9);
  EXPECT_EQ(fo, 16 * 9);
  EXPECT_DOUBLE_EQ(nn::init::gain(Nonlinearity::relu), std::sqrt(2.0));
  EXPECT_DOUBLE_EQ(nn::init::gain(Nonlinearity::tanh), 5.0 / 3.0);
  EXPECT_DOUBLE_EQ(nn::init::gain(Nonlinearity::leaky_relu, std::sqrt(5.0)), std::sqrt(2.0 / 6.0));
  EXPECT_DOUBLE_EQ(nn::init::gain(Nonlinearity::linear), 1.0);
  EXPECT_THROW(nn::init::fan_in_and_fan_out(Tensor<float>::empty({5})), ShapeError);
}

// 32768 draws: the sample variance of U(-b, b) has relative sd ~ 0.5%; normal ~ 0.8%.
// The tolerances (3%) are several sds wide.
TEST(Init, KaimingUniformBoundAndVariance) {
  Generator gen(1);
  Tensor<double> w = Tensor<double>::empty({256, 128});
  nn::init::kaiming_uniform_(w, gen, 0.0, FanMode::fan_in, Nonlinearity::relu);
  const double bound = std::sqrt(2.0) * std::sqrt(3.0 / 128);
  const Moments m = moments(w);
  EXPECT_LE(m.max_abs, bound);
  EXPECT_GT(m.max_abs, 0.99 * bound);
  EXPECT_NEAR(m.var, 2.0 / 128, 0.03 * 2.0 / 128);
  EXPECT_NEAR(m.mean, 0.0, 0.01 * bound);
  // fan_out mode: fan 256.
  nn::init::kaiming_uniform_(w, gen, 0.0, FanMode::fan_out, Nonlinearity::relu);
  EXPECT_NEAR(moments(w).var, 2.0 / 256, 0.03 * 2.0 / 256);
}

TEST(Init, KaimingNormalVariance) {
  Generator gen(2);
  Tensor<double> w = Tensor<double>::empty({128, 32, 2, 2});  // fan_in 128
  nn::init::kaiming_normal_(w, gen, 0.0, FanMode::fan_in, Nonlinearity::relu);
  EXPECT_NEAR(moments(w).var, 2.0 / 128, 0.03 * 2.0 / 128);
}

TEST(Init, XavierUniformAndNormal) {
  Generator gen(3);
  Tensor<double> w = Tensor<double>::empty({128, 256});
  nn::init::xavier_uniform_(w, gen, 2.0);
  const double bound = 2.0 * std::sqrt(6.0 / 384), var = 4.0 * 2.0 / 384;
  const Moments m = moments(w);
  EXPECT_LE(m.max_abs, bound);
  EXPECT_NEAR(m.var, var, 0.03 * var);
  nn::init::xavier_normal_(w, gen);
  EXPECT_NEAR(moments(w).var, 2.0 / 384, 0.03 * 2.0 / 384);
}

TEST(Init, LinearDefaultIsUniformOneOverSqrtFanIn) {
  Generator gen(4);
  nn::Linear<double> l({.in = 64, .out = 512}, gen);
  const double bound = 1.0 / 8.0;
  const Moments w = moments(l.weight().value()), b = moments(l.bias().value());
  EXPECT_LE(w.max_abs, bound);
  EXPECT_LE(b.max_abs, bound);
  EXPECT_NEAR(w.var, bound * bound / 3, 0.03 * bound * bound / 3);
}

void expect_orthonormal_rows_or_columns(const Tensor<double>& t, double g) {
  const index_t rows = t.shape()[0], cols = t.numel() / rows;
  const bool tall = rows >= cols;
  const index_t k = tall ? cols : rows;
  for (index_t a = 0; a < k; ++a)
    for (index_t b = 0; b < k; ++b) {
      double dot = 0;
      for (index_t i = 0; i < (tall ? rows : cols); ++i)
        dot += tall ? t[i * cols + a] * t[i * cols + b] : t[a * cols + i] * t[b * cols + i];
      EXPECT_NEAR(dot, a == b ? g * g : 0.0, 1e-12) << a << "," << b;
    }
}

TEST(Init, OrthogonalGivesOrthonormalColumnsOrRows) {
  Generator gen(5);
  Tensor<double> tall = Tensor<double>::empty({12, 5}), wide = Tensor<double>::empty({4, 9}),
                 conv = Tensor<double>::empty({8, 2, 3, 3}), square = Tensor<double>::empty({6, 6});
  nn::init::orthogonal_(tall, gen);
  expect_orthonormal_rows_or_columns(tall, 1.0);  // Q^T Q = I
  nn::init::orthogonal_(wide, gen);
  expect_orthonormal_rows_or_columns(wide, 1.0);  // Q Q^T = I
  nn::init::orthogonal_(conv, gen, 1.5);
  expect_orthonormal_rows_or_columns(conv, 1.5);
  nn::init::orthogonal_(square, gen);
  expect_orthonormal_rows_or_columns(square, 1.0);
  Tensor<double> vec = Tensor<double>::empty({3});
  EXPECT_THROW(nn::init::orthogonal_(vec, gen), ShapeError);
}

TEST(Init, ConstantsAndSameSeedSameValues) {
  Tensor<float> t = Tensor<float>::empty({3, 4});
  nn::init::constant_(t, 0.25);
  EXPECT_TRUE(bitwise_equal(t, Tensor<float>::full({3, 4}, 0.25f)));
  nn::init::zeros_(t);
  EXPECT_TRUE(bitwise_equal(t, Tensor<float>::zeros({3, 4})));
  nn::init::ones_(t);
  EXPECT_TRUE(bitwise_equal(t, Tensor<float>::ones({3, 4})));
  Generator g1(77), g2(77);
  Tensor<float> a = Tensor<float>::empty({10, 10}), b = Tensor<float>::empty({10, 10});
  nn::init::kaiming_uniform_(a, g1, std::sqrt(5.0));
  nn::init::kaiming_uniform_(b, g2, std::sqrt(5.0));
  EXPECT_TRUE(bitwise_equal(a, b));
  nn::init::orthogonal_(a, g1);
  nn::init::orthogonal_(b, g2);
  EXPECT_TRUE(bitwise_equal(a, b));
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec
