// fec/kernels/reduce.hpp: reductions along one dimension, viewed as [outer, n, inner].
//
// Each output element is summed in a fixed order (along the reduced dimension, first to
// last), whatever the thread count, so results are bitwise reproducible.
#pragma once

#include <limits>
#include <vector>

#include "fec/core/parallel.hpp"
#include "fec/core/tensor.hpp"

namespace fec::kernels {

/// The [outer, n, inner] view of reducing dimension `dim` of `shape`.
struct ReduceView {
  index_t outer = 1, n = 1, inner = 1;
};

inline ReduceView reduce_view(const Shape& shape, index_t dim) {
  ReduceView v;
  for (index_t d = 0; d < static_cast<index_t>(shape.size()); ++d) {
    if (d < dim) v.outer *= shape[d];
    else if (d == dim) v.n = shape[d];
    else v.inner *= shape[d];
  }
  return v;
}

/// `shape` with dimension `dim` set to 1 (keepdim) or removed.
inline Shape reduced_shape(const Shape& shape, index_t dim, bool keepdim) {
  Shape out = shape;
  if (keepdim) out[dim] = 1;
  else out.erase(out.begin() + dim);
  return out;
}

/// Sum along `dim` (already normalised).
template <std::floating_point T>
Tensor<T> sum_dim(const Tensor<T>& x, index_t dim, bool keepdim) {
  const ReduceView v = reduce_view(x.shape(), dim);
  Tensor<T> out = Tensor<T>::zeros(reduced_shape(x.shape(), dim, keepdim));
  const T* px = x.data();
  T* po = out.data();
  parallel_for(0, v.outer, std::max<index_t>(1, 16384 / std::max<index_t>(v.n * v.inner, 1)),
               [&](index_t lo, index_t hi) {
    for (index_t o = lo; o < hi; ++o) {
      const T* src = px + o * v.n * v.inner;
      T* dst = po + o * v.inner;
      if (v.inner == 1) {
        T acc = 0;
        for (index_t r = 0; r < v.n; ++r) acc += src[r];
        dst[0] = acc;
      } else {
        for (index_t r = 0; r < v.n; ++r)
          for (index_t i = 0; i < v.inner; ++i) dst[i] += src[r * v.inner + i];
      }
    }
  });
  return out;
}

/// Sum of all elements (sequential, fixed order, accumulated in double for accuracy).
template <std::floating_point T>
T sum_all(const Tensor<T>& x) {
  double acc = 0;
  const T* p = x.data();
  for (index_t i = 0; i < x.numel(); ++i) acc += p[i];
  return static_cast<T>(acc);
}

/// Max along `dim` and the index of the first maximum (NaN propagates, as in PyTorch).
template <std::floating_point T>
std::pair<Tensor<T>, std::vector<index_t>> max_dim(const Tensor<T>& x, index_t dim, bool keepdim) {
  const ReduceView v = reduce_view(x.shape(), dim);
  FEC_CHECK(v.n > 0, ShapeError, "max(): cannot reduce an empty dimension of shape ",
            to_string(x.shape()));
  Tensor<T> out = Tensor<T>::empty(reduced_shape(x.shape(), dim, keepdim));
  std::vector<index_t> arg(static_cast<std::size_t>(v.outer * v.inner));
  const T* px = x.data();
  T* po = out.data();
  for (index_t o = 0; o < v.outer; ++o)
    for (index_t i = 0; i < v.inner; ++i) {
      const T* src = px + o * v.n * v.inner + i;
      index_t best = 0;
      T bv = src[0];
      for (index_t r = 1; r < v.n && !std::isnan(bv); ++r) {
        const T val = src[r * v.inner];
        if (val > bv || std::isnan(val)) {
          bv = val;
          best = r;
        }
      }
      po[o * v.inner + i] = bv;
      arg[o * v.inner + i] = best;
    }
  return {std::move(out), std::move(arg)};
}

}  // namespace fec::kernels
