// fec/ops/arithmetic.hpp: add, sub, mul, div, neg, pow with NumPy broadcasting, their
// scalar forms and the C++ operators. Each op's forward and backward rule side by side.
#pragma once

#include <cmath>
#include <functional>
#include <type_traits>

#include "fec/ops/detail.hpp"

namespace fec {

template <std::floating_point T>
Var<T> add(const Var<T>& a, const Var<T>& b) {
  return autograd::record(kernels::zip(a.value(), b.value(), std::plus<T>{}, "add()"), "add", {&a, &b},
                          [](autograd::Node<T>& n) {
                            ops::detail::send(n, 0, n.grad);
                            ops::detail::send(n, 1, n.grad);
                          });
}

template <std::floating_point T>
Var<T> sub(const Var<T>& a, const Var<T>& b) {
  return autograd::record(kernels::zip(a.value(), b.value(), std::minus<T>{}, "sub()"), "sub", {&a, &b},
                          [](autograd::Node<T>& n) {
                            ops::detail::send(n, 0, n.grad);
                            if (n.input_needs_grad(1))
                              ops::detail::send(n, 1, kernels::map(n.grad, [](T g) { return -g; }));
                          });
}

template <std::floating_point T>
Var<T> mul(const Var<T>& a, const Var<T>& b) {
  return autograd::record(
      kernels::zip(a.value(), b.value(), std::multiplies<T>{}, "mul()"), "mul", {&a, &b},
      [](autograd::Node<T>& n) {
        if (n.input_needs_grad(0))
          ops::detail::send(n, 0, kernels::zip(n.grad, n.input_value(1), std::multiplies<T>{}, "mul()"));
        if (n.input_needs_grad(1))
          ops::detail::send(n, 1, kernels::zip(n.grad, n.input_value(0), std::multiplies<T>{}, "mul()"));
      });
}

template <std::floating_point T>
Var<T> div(const Var<T>& a, const Var<T>& b) {
  return autograd::record(
      kernels::zip(a.value(), b.value(), std::divides<T>{}, "div()"), "div", {&a, &b},
      [](autograd::Node<T>& n) {
        const Tensor<T>& bv = n.input_value(1);
        if (n.input_needs_grad(0))
          ops::detail::send(n, 0, kernels::zip(n.grad, bv, std::divides<T>{}, "div()"));
        if (n.input_needs_grad(1)) {  // d(a/b)/db = -out / b
          Tensor<T> q = kernels::zip(n.output_value(), bv, std::divides<T>{}, "div()");
          ops::detail::send(n, 1, kernels::zip(n.grad, q, [](T g, T v) { return -g * v; }, "div()"));
        }
      });
}

template <std::floating_point T>
Var<T> neg(const Var<T>& a) {
  return autograd::record(kernels::map(a.value(), [](T x) { return -x; }), "neg", {&a},
                          [](autograd::Node<T>& n) {
                            ops::detail::send(n, 0, kernels::map(n.grad, [](T g) { return -g; }));
                          });
}

/// a + s, a * s, ... with a scalar: no broadcasting tensor is made.
template <std::floating_point T>
Var<T> add(const Var<T>& a, std::type_identity_t<T> s) {
  return autograd::record(kernels::map(a.value(), [s](T x) { return x + s; }), "add_scalar", {&a},
                          [](autograd::Node<T>& n) { ops::detail::send(n, 0, n.grad); });
}
template <std::floating_point T>
Var<T> mul(const Var<T>& a, std::type_identity_t<T> s) {
  return autograd::record(kernels::map(a.value(), [s](T x) { return x * s; }), "mul_scalar", {&a},
                          [s](autograd::Node<T>& n) {
                            ops::detail::send(n, 0, kernels::map(n.grad, [s](T g) { return g * s; }));
                          });
}
/// s - a
template <std::floating_point T>
Var<T> rsub(std::type_identity_t<T> s, const Var<T>& a) {
  return autograd::record(kernels::map(a.value(), [s](T x) { return s - x; }), "rsub_scalar", {&a},
                          [](autograd::Node<T>& n) {
                            ops::detail::send(n, 0, kernels::map(n.grad, [](T g) { return -g; }));
                          });
}
/// s / a
template <std::floating_point T>
Var<T> rdiv(std::type_identity_t<T> s, const Var<T>& a) {
  return autograd::record(kernels::map(a.value(), [s](T x) { return s / x; }), "rdiv_scalar", {&a},
                          [](autograd::Node<T>& n) {
                            const Tensor<T>& x = n.input_value(0);
                            ops::detail::send(n, 0, ops::detail::map3(n.grad, n.output_value(), x,
                                                [](T g, T y, T xv) { return -g * y / xv; }));
                          });
}

/// a ** p for a scalar exponent.
template <std::floating_point T>
Var<T> pow(const Var<T>& a, std::type_identity_t<T> p) {
  return autograd::record(kernels::map(a.value(), [p](T x) { return std::pow(x, p); }), "pow_scalar",
                          {&a}, [p](autograd::Node<T>& n) {
                            ops::detail::send(n, 0, kernels::zip(n.grad, n.input_value(0),
                                [p](T g, T x) { return p == T(0) ? T(0) : g * p * std::pow(x, p - 1); },
                                "pow()"));
                          });
}

/// a ** b element-wise with broadcasting (d/db = out * log a).
template <std::floating_point T>
Var<T> pow(const Var<T>& a, const Var<T>& b) {
  return autograd::record(
      kernels::zip(a.value(), b.value(), [](T x, T y) { return std::pow(x, y); }, "pow()"), "pow", {&a, &b},
      [](autograd::Node<T>& n) {
        const Tensor<T>& av = n.input_value(0);
        const Tensor<T>& bv = n.input_value(1);
        if (n.input_needs_grad(0)) {
          Tensor<T> d = kernels::zip(av, bv, [](T x, T y) { return y == T(0) ? T(0) : y * std::pow(x, y - 1); },
                                     "pow()");
          ops::detail::send(n, 0, kernels::zip(n.grad, d, std::multiplies<T>{}, "pow()"));
        }
        if (n.input_needs_grad(1)) {
          Tensor<T> la = kernels::map(av, [](T x) { return std::log(x); });
          Tensor<T> d = kernels::zip(n.output_value(), la, std::multiplies<T>{}, "pow()");
          ops::detail::send(n, 1, kernels::zip(n.grad, d, std::multiplies<T>{}, "pow()"));
        }
      });
}

template <std::floating_point T> Var<T> operator+(const Var<T>& a, const Var<T>& b) { return add(a, b); }
template <std::floating_point T> Var<T> operator-(const Var<T>& a, const Var<T>& b) { return sub(a, b); }
template <std::floating_point T> Var<T> operator*(const Var<T>& a, const Var<T>& b) { return mul(a, b); }
template <std::floating_point T> Var<T> operator/(const Var<T>& a, const Var<T>& b) { return div(a, b); }
template <std::floating_point T> Var<T> operator-(const Var<T>& a) { return neg(a); }
template <std::floating_point T> Var<T> operator+(const Var<T>& a, std::type_identity_t<T> s) { return add(a, s); }
template <std::floating_point T> Var<T> operator+(std::type_identity_t<T> s, const Var<T>& a) { return add(a, s); }
template <std::floating_point T> Var<T> operator-(const Var<T>& a, std::type_identity_t<T> s) { return add(a, -s); }
template <std::floating_point T> Var<T> operator-(std::type_identity_t<T> s, const Var<T>& a) { return rsub(s, a); }
template <std::floating_point T> Var<T> operator*(const Var<T>& a, std::type_identity_t<T> s) { return mul(a, s); }
template <std::floating_point T> Var<T> operator*(std::type_identity_t<T> s, const Var<T>& a) { return mul(a, s); }
template <std::floating_point T> Var<T> operator/(const Var<T>& a, std::type_identity_t<T> s) { return mul(a, T(1) / s); }
template <std::floating_point T> Var<T> operator/(std::type_identity_t<T> s, const Var<T>& a) { return rdiv(s, a); }

}  // namespace fec
