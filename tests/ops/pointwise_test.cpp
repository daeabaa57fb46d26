// tests/ops/pointwise_test.cpp: forward values of fec/ops/pointwise.hpp against known
// constants and identities, PyTorch's gradient conventions at kinks, and stability.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "fec/core.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Tensor;
using fec::Var;
using T1 = Tensor<double>;

double at1(Var<double> (*f)(const Var<double>&), double x) { return f(Var<double>(T1::scalar(x))).item(); }

/// d f / d x at x, through backward().
template <class F>
double grad_at(F f, double x) {
  Var<double> v = fec::param(T1::scalar(x));
  f(v).backward();
  return v.grad().item();
}

TEST(Pointwise, KnownValuesAtOne) {
  // Phi(1), 1 * tanh(log(1 + e)), 1 * sigmoid(1): independent closed forms.
  EXPECT_NEAR(fec::gelu(Var<double>(T1::scalar(1.0))).item(), 0.8413447460685429, 1e-15);
  EXPECT_NEAR(at1(fec::mish<double>, 1.0), 0.8650983882673103, 1e-15);
  EXPECT_NEAR(at1(fec::silu<double>, 1.0), 0.7310585786300049, 1e-15);
  EXPECT_NEAR(at1(fec::softplus<double>, 1.0), std::log1p(std::numbers::e), 1e-15);
  // tanh form: 0.5 (1 + tanh(sqrt(2/pi) (1 + 0.044715))).
  EXPECT_NEAR(fec::gelu(Var<double>(T1::scalar(1.0)), fec::GeluApproximation::tanh).item(), 0.8411919906082768,
              1e-15);
  const double e = std::numbers::e;
  EXPECT_NEAR(at1(fec::mish<double>, 1.0), (e * e + 2 * e) / (e * e + 2 * e + 2), 1e-15);
}

TEST(Pointwise, IdentitiesOnARange) {
  fec::Generator g(11);
  const Var<double> x(fec::rand_uniform<double>({200}, g, -6.0, 6.0));
  const Var<double> p(fec::rand_uniform<double>({200}, g, 0.1, 10.0));
  const auto ex = fec::exp(x).value(), lg = fec::log(p).value(), sq = fec::sqrt(p).value();
  const auto th = fec::tanh(x).value(), sg = fec::sigmoid(x).value(), sp = fec::softplus(x).value();
  for (fec::index_t i = 0; i < 200; ++i) {
    const double xi = x.value()[i], pi = p.value()[i];
    EXPECT_NEAR(std::log(ex[i]), xi, 1e-13);
    EXPECT_NEAR(std::exp(lg[i]), pi, 1e-13 * pi);
    EXPECT_NEAR(sq[i] * sq[i], pi, 1e-13 * pi);
    EXPECT_NEAR(2 * (1 / (1 + std::exp(-2 * xi))) - 1, th[i], 1e-14);                   // tanh = 2 s(2x) - 1
    EXPECT_NEAR(sg[i] + 1 / (1 + std::exp(xi)), 1.0, 1e-15);                            // s(x) + s(-x) = 1
    EXPECT_NEAR(sp[i] - (xi > 0 ? xi + std::log1p(std::exp(-xi)) : std::log1p(std::exp(xi))), 0.0, 1e-14);
  }
}

TEST(Pointwise, SquareAbsNegRelu) {
  const Var<double> x(T1::from({5}, {-2.0, -0.5, 0.0, 0.5, 3.0}));
  EXPECT_EQ(fec::square(x).value().to_vector(), (std::vector<double>{4, 0.25, 0, 0.25, 9}));
  EXPECT_EQ(fec::abs(x).value().to_vector(), (std::vector<double>{2, 0.5, 0, 0.5, 3}));
  EXPECT_EQ(fec::relu(x).value().to_vector(), (std::vector<double>{0, 0, 0, 0.5, 3}));
  EXPECT_TRUE(std::isnan(fec::relu(Var<double>(T1::from({1}, {std::nan("")}))).value().at({0})));  // as torch.relu
  EXPECT_EQ(fec::leaky_relu(x, 0.1).value().to_vector(), (std::vector<double>{-0.2, -0.05, 0, 0.5, 3}));
  EXPECT_EQ(fec::clamp(x, -1.0, 1.0).value().to_vector(), (std::vector<double>{-1, -0.5, 0, 0.5, 1}));
}

TEST(Pointwise, PyTorchGradientConventionsAtKinks) {
  EXPECT_EQ(grad_at([](const Var<double>& v) { return fec::abs(v); }, 0.0), 0.0);   // abs'(0) = 0
  EXPECT_EQ(grad_at([](const Var<double>& v) { return fec::relu(v); }, 0.0), 0.0);  // relu'(0) = 0
  EXPECT_EQ(grad_at([](const Var<double>& v) { return fec::leaky_relu(v, 0.2); }, 0.0), 0.2);
  // clamp passes the gradient on the boundary itself (min <= x <= max), blocks outside.
  auto cl = [](const Var<double>& v) { return fec::clamp(v, -1.0, 2.0); };
  EXPECT_EQ(grad_at(cl, -1.0), 1.0);
  EXPECT_EQ(grad_at(cl, 2.0), 1.0);
  EXPECT_EQ(grad_at(cl, 2.0001), 0.0);
  EXPECT_EQ(grad_at(cl, -1.0001), 0.0);
  EXPECT_EQ(grad_at([](const Var<double>& v) { return fec::abs(v); }, -3.0), -1.0);
}

TEST(Pointwise, StableAtExtremes) {
  const Var<float> x(Tensor<float>::from({4}, {-1000.f, -100.f, 100.f, 1000.f}));
  for (const auto& y : {fec::sigmoid(x), fec::softplus(x), fec::silu(x), fec::mish(x), fec::tanh(x), fec::gelu(x),
                        fec::gelu(x, fec::GeluApproximation::tanh)})
    for (float v : y.value().span()) EXPECT_TRUE(std::isfinite(v)) << y.op_name();
  EXPECT_EQ(fec::sigmoid(x).value()[0], 0.f);
  EXPECT_EQ(fec::sigmoid(x).value()[3], 1.f);
  EXPECT_EQ(fec::softplus(x).value()[3], 1000.f);
  EXPECT_EQ(fec::softplus(x).value()[0], 0.f);
  // The gradients stay finite too.
  Var<float> p = fec::param(x.value().clone());
  fec::sum(fec::mish(p) + fec::softplus(p) + fec::sigmoid(p)).backward();
  for (float v : p.grad().span()) EXPECT_TRUE(std::isfinite(v));
}

TEST(Pointwise, ClampRejectsInvertedBounds) {
  const Var<double> x(T1::zeros({2}));
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([&] { fec::clamp(x, 1.0, -1.0); }, {"clamp()", "1", "-1"}));
}

TEST(Pointwise, EluSinCosValuesAndTorchsGradientAtZero) {
  // elu: x for x > 0, alpha (e^x - 1) below; torch's derivative at 0 is alpha.
  const Var<double> x(T1::from({4}, {-2.0, -0.5, 0.0, 1.5}));
  EXPECT_NEAR(fec::elu(x).value()[0], std::expm1(-2.0), 1e-15);
  EXPECT_NEAR(fec::elu(x, 0.3).value()[1], 0.3 * std::expm1(-0.5), 1e-15);
  EXPECT_EQ(fec::elu(x, 0.3).value()[2], 0.0);
  EXPECT_EQ(fec::elu(x, 0.3).value()[3], 1.5);
  EXPECT_EQ(grad_at([](const Var<double>& v) { return fec::elu(v, 0.3); }, 0.0), 0.3);
  EXPECT_EQ(grad_at([](const Var<double>& v) { return fec::elu(v, 0.3); }, 2.0), 1.0);
  EXPECT_NEAR(grad_at([](const Var<double>& v) { return fec::elu(v, 2.0); }, -1.0), 2.0 * std::exp(-1.0), 1e-15);
  // sin^2 + cos^2 = 1 and the derivatives at pi/3.
  const Var<double> t(T1::from({3}, {-1.0, 0.3, 2.5}));
  const T1 s = fec::sin(t).value(), c = fec::cos(t).value();
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(s[i] * s[i] + c[i] * c[i], 1.0, 1e-15);
  const double third = std::numbers::pi / 3;
  EXPECT_NEAR(grad_at([](const Var<double>& v) { return fec::sin(v); }, third), 0.5, 1e-15);
  EXPECT_NEAR(grad_at([](const Var<double>& v) { return fec::cos(v); }, third), -std::sqrt(3.0) / 2, 1e-15);
}

}  // namespace FEC_TEST_UNIT
