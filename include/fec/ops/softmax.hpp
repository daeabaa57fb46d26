// fec/ops/softmax.hpp: softmax and log_softmax along one dimension, computed with the
// max subtracted (no overflow), with their closed-form backward rules:
//   softmax:     dx = y * (g - sum(g * y))
//   log_softmax: dx = g - exp(y) * sum(g)
#pragma once

#include <cmath>

#include "fec/kernels/elementwise.hpp"  // lane_sum
#include "fec/kernels/reduce.hpp"
#include "fec/ops/detail.hpp"

namespace fec {

namespace ops::detail {

/// y = softmax(x) (log = false) or log_softmax(x) along the [outer, n, inner] view.
template <std::floating_point T>
Tensor<T> softmax_forward(const Tensor<T>& x, index_t dim, bool log) {
  const auto v = kernels::reduce_view(x.shape(), dim);
  Tensor<T> y = Tensor<T>::empty(x.shape());
  const T* px = x.data();
  T* py = y.data();
  parallel_for(0, v.outer, std::max<index_t>(1, 16384 / std::max<index_t>(v.n * v.inner, 1)),
               [&](index_t lo, index_t hi) {
    for (index_t o = lo; o < hi; ++o)
      for (index_t i = 0; i < v.inner; ++i) {
        const T* src = px + o * v.n * v.inner + i;
        T* dst = py + o * v.n * v.inner + i;
        T m = -std::numeric_limits<T>::infinity();
        for (index_t r = 0; r < v.n; ++r) m = std::max(m, src[r * v.inner]);
        T s = 0;
        for (index_t r = 0; r < v.n; ++r) s += std::exp(src[r * v.inner] - m);
        if (log) {  // (x - m) - log(s): adding m to log(s) first would round away digits of it
          const T ls = std::log(s);
          for (index_t r = 0; r < v.n; ++r) dst[r * v.inner] = (src[r * v.inner] - m) - ls;
        } else {
          for (index_t r = 0; r < v.n; ++r) dst[r * v.inner] = std::exp(src[r * v.inner] - m) / s;
        }
      }
  });
  return y;
}

template <std::floating_point T>
Tensor<T> softmax_backward(const Tensor<T>& g, const Tensor<T>& y, index_t dim, bool log) {
  const auto v = kernels::reduce_view(y.shape(), dim);
  Tensor<T> dx = Tensor<T>::empty(y.shape());
  const T* pg = g.data();
  const T* py = y.data();
  T* pd = dx.data();
  parallel_for(0, v.outer, std::max<index_t>(1, 16384 / std::max<index_t>(v.n * v.inner, 1)),
               [&](index_t lo, index_t hi) {
    for (index_t o = lo; o < hi; ++o) {
      if (v.inner == 1) {  // along the last dimension: contiguous loops that vectorize
        const T* go = pg + o * v.n;
        const T* yo = py + o * v.n;
        T* d = pd + o * v.n;
        if (log) {
          const T s = kernels::lane_sum(go, v.n);
          for (index_t r = 0; r < v.n; ++r) d[r] = go[r] - std::exp(yo[r]) * s;
        } else {
          const T s = kernels::lane_sum(go, v.n, yo);
          for (index_t r = 0; r < v.n; ++r) d[r] = yo[r] * (go[r] - s);
        }
        continue;
      }
      for (index_t i = 0; i < v.inner; ++i) {
        const index_t base = o * v.n * v.inner + i;
        T s = 0;
        for (index_t r = 0; r < v.n; ++r) {
          const index_t k = base + r * v.inner;
          s += log ? pg[k] : pg[k] * py[k];
        }
        for (index_t r = 0; r < v.n; ++r) {
          const index_t k = base + r * v.inner;
          pd[k] = log ? pg[k] - std::exp(py[k]) * s : py[k] * (pg[k] - s);
        }
      }
    }
  });
  return dx;
}

}  // namespace ops::detail

template <std::floating_point T>
Var<T> softmax(const Var<T>& x, index_t dim) {
  const index_t d = normalize_dim(dim, x.dim(), "softmax()");
  return autograd::record(ops::detail::softmax_forward(x.value(), d, false), "softmax", {&x},
                          [d](autograd::Node<T>& n) {
                            ops::detail::send(n, 0, ops::detail::softmax_backward(n.grad, n.output_value(), d, false));
                          });
}

template <std::floating_point T>
Var<T> log_softmax(const Var<T>& x, index_t dim) {
  const index_t d = normalize_dim(dim, x.dim(), "log_softmax()");
  return autograd::record(ops::detail::softmax_forward(x.value(), d, true), "log_softmax", {&x},
                          [d](autograd::Node<T>& n) {
                            ops::detail::send(n, 0, ops::detail::softmax_backward(n.grad, n.output_value(), d, true));
                          });
}

}  // namespace fec
