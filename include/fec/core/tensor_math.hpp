// fec/core/tensor_math.hpp: arithmetic on Tensor values, no graph (schedulers, replay
// buffers, metrics, optimizer-style updates). `+ - * /` between tensors broadcast as NumPy
// does and also take a scalar on either side; `+= -= *= /=` write into the left tensor in
// place (the right side must broadcast to its shape); unary minus; map(t, f); element-wise
// clamp, sqrt, exp, log, abs, square, pow; and sum, mean, max, min of all elements as
// numbers (sum and mean accumulated in double, in a fixed order).
//
// These never record autograd nodes: for differentiable arithmetic use Var (ops/). A
// tensor's buffer is shared by its copies (Tensor is a handle), so an in-place operator
// changes every handle to that buffer, a Var's value included.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <type_traits>

#include "fec/core/tensor.hpp"
#include "fec/kernels/elementwise.hpp"
#include "fec/kernels/reduce.hpp"

namespace fec {

namespace detail::tensor_math {

template <std::floating_point T>
void require_defined(const Tensor<T>& t, const char* call, const char* which = "the tensor") {
  FEC_CHECK(t.defined(), ValueError, call, ": ", which, " is undefined");
}

template <std::floating_point T, class F>
Tensor<T> binary(const Tensor<T>& a, const Tensor<T>& b, F f, const char* call) {
  require_defined(a, call, "the left tensor");
  require_defined(b, call, "the right tensor");
  return kernels::zip(a, b, f, call);
}

/// a = f(a, b) in place, b broadcast to a's shape.
template <std::floating_point T, class F>
Tensor<T>& binary_inplace(Tensor<T>& a, const Tensor<T>& b, F f, const char* call) {
  require_defined(a, call, "the left tensor");
  require_defined(b, call, "the right tensor");
  FEC_CHECK(broadcast_shapes(a.shape(), b.shape(), call) == a.shape(), ShapeError, call, ": the right shape ",
            to_string(b.shape()), " does not broadcast to the left shape ", to_string(a.shape()));
  // A right side that overlaps the left differently (a broadcast view of it) is read
  // before any write: copy it first. The same elements in the same order are safe.
  const bool alias = b.shares_storage_with(a) && !(b.data() == a.data() && b.shape() == a.shape());
  const Tensor<T> rhs = alias ? b.clone() : b;
  if (a.numel() > 0) {
    T* pa = a.data();
    const T* pb = rhs.data();
    if (rhs.shape() == a.shape()) {
      parallel_for(0, a.numel(), 32768, [&](index_t lo, index_t hi) {
        for (index_t i = lo; i < hi; ++i) pa[i] = f(pa[i], pb[i]);
      });
    } else {
      const auto loop = kernels::detail::make_broadcast_loop(a.shape(), a.shape(), rhs.shape());
      kernels::detail::walk(loop, [&](index_t oo, index_t ao, index_t bo, index_t n, index_t as, index_t bs) {
        for (index_t i = 0; i < n; ++i) pa[oo + i] = f(pa[ao + i * as], pb[bo + i * bs]);
      });
    }
  }
  a.mark_modified();  // a backward rule that saved the old value now refuses to run
  return a;
}

/// a = f(a) in place.
template <std::floating_point T, class F>
Tensor<T>& unary_inplace(Tensor<T>& a, F f, const char* call) {
  require_defined(a, call);
  T* pa = a.data();
  parallel_for(0, a.numel(), 32768, [&](index_t lo, index_t hi) {
    for (index_t i = lo; i < hi; ++i) pa[i] = f(pa[i]);
  });
  a.mark_modified();  // a backward rule that saved the old value now refuses to run
  return a;
}

}  // namespace detail::tensor_math

/// f applied to every element: a new tensor of the same shape. f takes and returns T.
template <std::floating_point T, class F>
  requires std::is_invocable_r_v<T, F, T>
Tensor<T> map(const Tensor<T>& t, F f) {
  detail::tensor_math::require_defined(t, "map()");
  return kernels::map(t, f);
}

// Tensor (op) Tensor, broadcast.
template <std::floating_point T>
Tensor<T> operator+(const Tensor<T>& a, const Tensor<T>& b) {
  return detail::tensor_math::binary(a, b, [](T x, T y) { return x + y; }, "operator+(Tensor, Tensor)");
}
template <std::floating_point T>
Tensor<T> operator-(const Tensor<T>& a, const Tensor<T>& b) {
  return detail::tensor_math::binary(a, b, [](T x, T y) { return x - y; }, "operator-(Tensor, Tensor)");
}
template <std::floating_point T>
Tensor<T> operator*(const Tensor<T>& a, const Tensor<T>& b) {
  return detail::tensor_math::binary(a, b, [](T x, T y) { return x * y; }, "operator*(Tensor, Tensor)");
}
template <std::floating_point T>
Tensor<T> operator/(const Tensor<T>& a, const Tensor<T>& b) {
  return detail::tensor_math::binary(a, b, [](T x, T y) { return x / y; }, "operator/(Tensor, Tensor)");
}

// Tensor (op) scalar and scalar (op) Tensor.
template <std::floating_point T>
Tensor<T> operator+(const Tensor<T>& a, std::type_identity_t<T> s) {
  detail::tensor_math::require_defined(a, "operator+(Tensor, scalar)");
  return kernels::map(a, [s](T x) { return x + s; });
}
template <std::floating_point T>
Tensor<T> operator+(std::type_identity_t<T> s, const Tensor<T>& a) {
  detail::tensor_math::require_defined(a, "operator+(scalar, Tensor)");
  return kernels::map(a, [s](T x) { return s + x; });
}
template <std::floating_point T>
Tensor<T> operator-(const Tensor<T>& a, std::type_identity_t<T> s) {
  detail::tensor_math::require_defined(a, "operator-(Tensor, scalar)");
  return kernels::map(a, [s](T x) { return x - s; });
}
template <std::floating_point T>
Tensor<T> operator-(std::type_identity_t<T> s, const Tensor<T>& a) {
  detail::tensor_math::require_defined(a, "operator-(scalar, Tensor)");
  return kernels::map(a, [s](T x) { return s - x; });
}
template <std::floating_point T>
Tensor<T> operator*(const Tensor<T>& a, std::type_identity_t<T> s) {
  detail::tensor_math::require_defined(a, "operator*(Tensor, scalar)");
  return kernels::map(a, [s](T x) { return x * s; });
}
template <std::floating_point T>
Tensor<T> operator*(std::type_identity_t<T> s, const Tensor<T>& a) {
  detail::tensor_math::require_defined(a, "operator*(scalar, Tensor)");
  return kernels::map(a, [s](T x) { return s * x; });
}
template <std::floating_point T>
Tensor<T> operator/(const Tensor<T>& a, std::type_identity_t<T> s) {
  detail::tensor_math::require_defined(a, "operator/(Tensor, scalar)");
  return kernels::map(a, [s](T x) { return x / s; });
}
template <std::floating_point T>
Tensor<T> operator/(std::type_identity_t<T> s, const Tensor<T>& a) {
  detail::tensor_math::require_defined(a, "operator/(scalar, Tensor)");
  return kernels::map(a, [s](T x) { return s / x; });
}
template <std::floating_point T>
Tensor<T> operator-(const Tensor<T>& a) {
  detail::tensor_math::require_defined(a, "operator-(Tensor)");
  return kernels::map(a, [](T x) { return -x; });
}

// In place: the left tensor keeps its shape and buffer.
template <std::floating_point T>
Tensor<T>& operator+=(Tensor<T>& a, const Tensor<T>& b) {
  return detail::tensor_math::binary_inplace(a, b, [](T x, T y) { return x + y; }, "operator+=(Tensor, Tensor)");
}
template <std::floating_point T>
Tensor<T>& operator-=(Tensor<T>& a, const Tensor<T>& b) {
  return detail::tensor_math::binary_inplace(a, b, [](T x, T y) { return x - y; }, "operator-=(Tensor, Tensor)");
}
template <std::floating_point T>
Tensor<T>& operator*=(Tensor<T>& a, const Tensor<T>& b) {
  return detail::tensor_math::binary_inplace(a, b, [](T x, T y) { return x * y; }, "operator*=(Tensor, Tensor)");
}
template <std::floating_point T>
Tensor<T>& operator/=(Tensor<T>& a, const Tensor<T>& b) {
  return detail::tensor_math::binary_inplace(a, b, [](T x, T y) { return x / y; }, "operator/=(Tensor, Tensor)");
}
template <std::floating_point T>
Tensor<T>& operator+=(Tensor<T>& a, std::type_identity_t<T> s) {
  return detail::tensor_math::unary_inplace(a, [s](T x) { return x + s; }, "operator+=(Tensor, scalar)");
}
template <std::floating_point T>
Tensor<T>& operator-=(Tensor<T>& a, std::type_identity_t<T> s) {
  return detail::tensor_math::unary_inplace(a, [s](T x) { return x - s; }, "operator-=(Tensor, scalar)");
}
template <std::floating_point T>
Tensor<T>& operator*=(Tensor<T>& a, std::type_identity_t<T> s) {
  return detail::tensor_math::unary_inplace(a, [s](T x) { return x * s; }, "operator*=(Tensor, scalar)");
}
template <std::floating_point T>
Tensor<T>& operator/=(Tensor<T>& a, std::type_identity_t<T> s) {
  return detail::tensor_math::unary_inplace(a, [s](T x) { return x / s; }, "operator/=(Tensor, scalar)");
}

// Element-wise functions (new tensors).
template <std::floating_point T>
Tensor<T> sqrt(const Tensor<T>& t) {
  detail::tensor_math::require_defined(t, "sqrt(Tensor)");
  return kernels::map(t, [](T x) { return std::sqrt(x); });
}
template <std::floating_point T>
Tensor<T> exp(const Tensor<T>& t) {
  detail::tensor_math::require_defined(t, "exp(Tensor)");
  return kernels::map(t, [](T x) { return std::exp(x); });
}
template <std::floating_point T>
Tensor<T> log(const Tensor<T>& t) {
  detail::tensor_math::require_defined(t, "log(Tensor)");
  return kernels::map(t, [](T x) { return std::log(x); });
}
template <std::floating_point T>
Tensor<T> abs(const Tensor<T>& t) {
  detail::tensor_math::require_defined(t, "abs(Tensor)");
  return kernels::map(t, [](T x) { return std::abs(x); });
}
template <std::floating_point T>
Tensor<T> square(const Tensor<T>& t) {
  detail::tensor_math::require_defined(t, "square(Tensor)");
  return kernels::map(t, [](T x) { return x * x; });
}
template <std::floating_point T>
Tensor<T> pow(const Tensor<T>& t, std::type_identity_t<T> p) {
  detail::tensor_math::require_defined(t, "pow(Tensor)");
  return kernels::map(t, [p](T x) { return std::pow(x, p); });
}
/// Clamps every element to [lo, hi] (NaN stays NaN, as in torch.clamp).
template <std::floating_point T>
Tensor<T> clamp(const Tensor<T>& t, std::type_identity_t<T> lo, std::type_identity_t<T> hi) {
  detail::tensor_math::require_defined(t, "clamp(Tensor)");
  FEC_CHECK(!(lo > hi), ValueError, "clamp(Tensor): min ", lo, " > max ", hi);
  return kernels::map(t, [lo, hi](T x) { return std::isnan(x) ? x : std::min(std::max(x, lo), hi); });
}

// Reductions of all elements to a number.
/// Sum of every element (0 for an empty tensor), accumulated in double in index order.
template <std::floating_point T>
T sum(const Tensor<T>& t) {
  detail::tensor_math::require_defined(t, "sum(Tensor)");
  return kernels::sum_all(t);
}
/// Mean of every element; NaN for an empty tensor (torch.mean's result).
template <std::floating_point T>
T mean(const Tensor<T>& t) {
  detail::tensor_math::require_defined(t, "mean(Tensor)");
  if (t.numel() == 0) return std::numeric_limits<T>::quiet_NaN();
  double acc = 0;
  const T* p = t.data();
  for (index_t i = 0; i < t.numel(); ++i) acc += p[i];
  return static_cast<T>(acc / static_cast<double>(t.numel()));
}

namespace detail::tensor_math {
template <bool Larger, std::floating_point T>
T extreme(const Tensor<T>& t, const char* call) {
  require_defined(t, call);
  FEC_CHECK(t.numel() > 0, ShapeError, call, ": empty tensor of shape ", to_string(t.shape()));
  const T* p = t.data();
  T best = p[0];
  for (index_t i = 1; i < t.numel() && !std::isnan(best); ++i)
    if (std::isnan(p[i]) || (Larger ? p[i] > best : p[i] < best)) best = p[i];
  return best;
}
}  // namespace detail::tensor_math

/// Largest element (NaN if any element is NaN); throws on an empty tensor.
template <std::floating_point T>
T max(const Tensor<T>& t) {
  return detail::tensor_math::extreme<true>(t, "max(Tensor)");
}
/// Smallest element (NaN if any element is NaN); throws on an empty tensor.
template <std::floating_point T>
T min(const Tensor<T>& t) {
  return detail::tensor_math::extreme<false>(t, "min(Tensor)");
}

}  // namespace fec
