// fec/ops/pointwise.hpp: element-wise functions and activations. Each is one forward
// function f(x) and one derivative df(x, y) (y = f(x), reused where it is cheaper),
// both written here; the backward multiplies the output gradient by df.
// Formulas follow torch.nn.functional (gelu exact and tanh forms, mish, silu, softplus, elu).
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>
#include <type_traits>

#include "fec/ops/detail.hpp"

namespace fec {

namespace ops::detail {

/// An element-wise op y = f(x) with derivative dy/dx = df(x, y).
template <std::floating_point T, class F, class DF>
Var<T> pointwise(const Var<T>& a, const char* op, F f, DF df) {
  return autograd::record(kernels::map(a.value(), f), op, {&a}, [df](autograd::Node<T>& n) {
    send(n, 0, map3(n.grad, n.input_value(0), n.output_value(), [&df](T g, T x, T y) { return g * df(x, y); }));
  });
}

template <std::floating_point T>
T stable_sigmoid(T x) {
  if (x >= 0) return T(1) / (T(1) + std::exp(-x));
  const T e = std::exp(x);
  return e / (T(1) + e);
}

/// log(1 + exp(x)) without overflow.
template <std::floating_point T>
T stable_softplus(T x) {
  return std::max(x, T(0)) + std::log1p(std::exp(-std::abs(x)));
}

}  // namespace ops::detail

template <std::floating_point T>
Var<T> exp(const Var<T>& a) {
  return ops::detail::pointwise(a, "exp", [](T x) { return std::exp(x); }, [](T, T y) { return y; });
}
template <std::floating_point T>
Var<T> log(const Var<T>& a) {
  return ops::detail::pointwise(a, "log", [](T x) { return std::log(x); }, [](T x, T) { return T(1) / x; });
}
template <std::floating_point T>
Var<T> sqrt(const Var<T>& a) {
  return ops::detail::pointwise(a, "sqrt", [](T x) { return std::sqrt(x); },
                                [](T, T y) { return T(0.5) / y; });
}
template <std::floating_point T>
Var<T> square(const Var<T>& a) {
  return ops::detail::pointwise(a, "square", [](T x) { return x * x; }, [](T x, T) { return T(2) * x; });
}
/// |x|; the gradient at 0 is 0 (as in PyTorch).
template <std::floating_point T>
Var<T> abs(const Var<T>& a) {
  return ops::detail::pointwise(a, "abs", [](T x) { return std::abs(x); },
                                [](T x, T) { return x > 0 ? T(1) : (x < 0 ? T(-1) : T(0)); });
}
/// Clamps to [lo, hi]; the gradient passes where lo <= x <= hi (PyTorch's rule).
template <std::floating_point T>
Var<T> clamp(const Var<T>& a, std::type_identity_t<T> lo, std::type_identity_t<T> hi) {
  FEC_CHECK(!(lo > hi), ValueError, "clamp(): min ", lo, " > max ", hi);
  return ops::detail::pointwise(a, "clamp", [lo, hi](T x) { return std::min(std::max(x, lo), hi); },
                                [lo, hi](T x, T) { return (x >= lo && x <= hi) ? T(1) : T(0); });
}
template <std::floating_point T>
Var<T> tanh(const Var<T>& a) {
  return ops::detail::pointwise(a, "tanh", [](T x) { return std::tanh(x); },
                                [](T, T y) { return T(1) - y * y; });
}
template <std::floating_point T>
Var<T> sigmoid(const Var<T>& a) {
  return ops::detail::pointwise(a, "sigmoid", [](T x) { return ops::detail::stable_sigmoid(x); },
                                [](T, T y) { return y * (T(1) - y); });
}
/// max(x, 0); the gradient at 0 is 0. A NaN stays NaN, as in torch.relu, so a poisoned
/// activation reaches the loss instead of vanishing.
template <std::floating_point T>
Var<T> relu(const Var<T>& a) {
  return ops::detail::pointwise(a, "relu", [](T x) { return x > 0 || std::isnan(x) ? x : T(0); },
                                [](T x, T) { return x > 0 ? T(1) : T(0); });
}
template <std::floating_point T>
Var<T> leaky_relu(const Var<T>& a, std::type_identity_t<T> negative_slope = T(0.01)) {
  const T s = negative_slope;
  return ops::detail::pointwise(a, "leaky_relu", [s](T x) { return x > 0 ? x : s * x; },
                                [s](T x, T) { return x > 0 ? T(1) : s; });
}
/// log(1 + exp(x)).
template <std::floating_point T>
Var<T> softplus(const Var<T>& a) {
  return ops::detail::pointwise(a, "softplus", [](T x) { return ops::detail::stable_softplus(x); },
                                [](T x, T) { return ops::detail::stable_sigmoid(x); });
}
/// x * sigmoid(x) (a.k.a. swish).
template <std::floating_point T>
Var<T> silu(const Var<T>& a) {
  return ops::detail::pointwise(a, "silu", [](T x) { return x * ops::detail::stable_sigmoid(x); },
                                [](T x, T) {
                                  const T s = ops::detail::stable_sigmoid(x);
                                  return s * (T(1) + x * (T(1) - s));
                                });
}
/// x * tanh(softplus(x)).
template <std::floating_point T>
Var<T> mish(const Var<T>& a) {
  return ops::detail::pointwise(a, "mish", [](T x) { return x * std::tanh(ops::detail::stable_softplus(x)); },
                                [](T x, T) {
                                  const T t = std::tanh(ops::detail::stable_softplus(x));
                                  return t + x * (T(1) - t * t) * ops::detail::stable_sigmoid(x);
                                });
}

template <std::floating_point T>
Var<T> sin(const Var<T>& a) {
  return ops::detail::pointwise(a, "sin", [](T x) { return std::sin(x); }, [](T x, T) { return std::cos(x); });
}
template <std::floating_point T>
Var<T> cos(const Var<T>& a) {
  return ops::detail::pointwise(a, "cos", [](T x) { return std::cos(x); }, [](T x, T) { return -std::sin(x); });
}

/// x for x > 0, alpha (exp(x) - 1) otherwise (torch.nn.functional.elu). The derivative at 0
/// is alpha, torch's choice (its rule tests x <= 0).
template <std::floating_point T>
Var<T> elu(const Var<T>& a, std::type_identity_t<T> alpha = T(1)) {
  return ops::detail::pointwise(a, "elu", [alpha](T x) { return x > 0 ? x : alpha * std::expm1(x); },
                                [alpha](T x, T) { return x > 0 ? T(1) : alpha * std::exp(x); });
}

/// How gelu approximates the Gaussian CDF (torch's approximate="none" / "tanh").
enum class GeluApproximation { none, tanh };

template <std::floating_point T>
Var<T> gelu(const Var<T>& a, GeluApproximation approx = GeluApproximation::none) {
  constexpr T inv_sqrt2 = T(0.70710678118654752440);
  constexpr T inv_sqrt_2pi = T(0.39894228040143267794);
  if (approx == GeluApproximation::none)
    return ops::detail::pointwise(a, "gelu", [](T x) { return T(0.5) * x * (T(1) + std::erf(x * inv_sqrt2)); },
                                  [](T x, T) {
                                    const T cdf = T(0.5) * (T(1) + std::erf(x * inv_sqrt2));
                                    return cdf + x * inv_sqrt_2pi * std::exp(T(-0.5) * x * x);
                                  });
  constexpr T k = T(0.79788456080286535588);  // sqrt(2 / pi)
  constexpr T c = T(0.044715);
  return ops::detail::pointwise(a, "gelu_tanh",
                                [](T x) { return T(0.5) * x * (T(1) + std::tanh(k * (x + c * x * x * x))); },
                                [](T x, T) {
                                  const T t = std::tanh(k * (x + c * x * x * x));
                                  return T(0.5) * (T(1) + t) +
                                         T(0.5) * x * (T(1) - t * t) * k * (T(1) + T(3) * c * x * x);
                                });
}

}  // namespace fec
