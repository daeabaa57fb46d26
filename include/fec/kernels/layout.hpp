// fec/kernels/layout.hpp: copies that change layout: permute, slice (with step),
// concat along a dimension, index_select, and their scatter counterparts for backward.
#pragma once

#include <numeric>
#include <vector>

#include "fec/core/parallel.hpp"
#include "fec/core/tensor.hpp"

namespace fec::kernels {

/// out[i_0..i_r] = x[i_perm...]: out.shape[d] = x.shape[perm[d]]. The permutation is a Shape,
/// the library's inline index list, so permuting allocates nothing but the output.
template <std::floating_point T>
Tensor<T> permute(const Tensor<T>& x, const Shape& perm) {
  const index_t rank = x.dim();
  Shape out_shape(rank), src_strides(rank);
  const Shape xs = contiguous_strides(x.shape());
  for (index_t d = 0; d < rank; ++d) {
    out_shape[d] = x.shape()[perm[d]];
    src_strides[d] = xs[perm[d]];
  }
  Tensor<T> out = Tensor<T>::empty(out_shape);
  if (out.numel() == 0) return out;
  if (rank == 0) {
    out[0] = x[0];
    return out;
  }
  const index_t n_inner = out_shape[rank - 1], inner_stride = src_strides[rank - 1];
  const index_t rows = out.numel() / n_inner;
  const T* px = x.data();
  T* po = out.data();
  parallel_for(0, rows, std::max<index_t>(1, 16384 / n_inner), [&](index_t lo, index_t hi) {
    for (index_t row = lo; row < hi; ++row) {
      index_t rem = row, src = 0;
      for (index_t d = rank - 2; d >= 0; --d) {
        src += (rem % out_shape[d]) * src_strides[d];
        rem /= out_shape[d];
      }
      T* o = po + row * n_inner;
      const T* s = px + src;
      for (index_t i = 0; i < n_inner; ++i) o[i] = s[i * inner_stride];
    }
  });
  return out;
}

/// The inverse permutation: inverse(perm)[perm[d]] = d.
inline Shape inverse_permutation(const Shape& perm) {
  Shape inv(perm.size());
  for (std::size_t d = 0; d < perm.size(); ++d) inv[perm[d]] = static_cast<index_t>(d);
  return inv;
}

/// Elements start, start+step, ... (< end) along `dim`; a strided copy.
template <std::floating_point T>
Tensor<T> slice(const Tensor<T>& x, index_t dim, index_t start, index_t end, index_t step) {
  Shape shape = x.shape();
  const index_t len = end > start ? (end - start + step - 1) / step : 0;
  shape[dim] = len;
  Tensor<T> out = Tensor<T>::empty(shape);
  index_t outer = 1, inner = 1;
  for (index_t d = 0; d < dim; ++d) outer *= x.shape()[d];
  for (index_t d = dim + 1; d < x.dim(); ++d) inner *= x.shape()[d];
  const index_t n = x.shape()[dim];
  for (index_t o = 0; o < outer; ++o)
    for (index_t j = 0; j < len; ++j)
      std::copy_n(x.data() + (o * n + start + j * step) * inner, inner,
                  out.data() + (o * len + j) * inner);
  return out;
}

/// Adds `g` (a slice's gradient) into `into` at the slice's positions.
template <std::floating_point T>
void slice_scatter_add(Tensor<T>& into, const Tensor<T>& g, index_t dim, index_t start, index_t step) {
  index_t outer = 1, inner = 1;
  for (index_t d = 0; d < dim; ++d) outer *= into.shape()[d];
  for (index_t d = dim + 1; d < into.dim(); ++d) inner *= into.shape()[d];
  const index_t n = into.shape()[dim], len = g.shape()[dim];
  for (index_t o = 0; o < outer; ++o)
    for (index_t j = 0; j < len; ++j) {
      T* dst = into.data() + (o * n + start + j * step) * inner;
      const T* src = g.data() + (o * len + j) * inner;
      for (index_t i = 0; i < inner; ++i) dst[i] += src[i];
    }
}

/// Rows indices[k] of `x` along `dim`, in order (indices may repeat).
template <std::floating_point T>
Tensor<T> index_select(const Tensor<T>& x, index_t dim, const std::vector<index_t>& indices) {
  Shape shape = x.shape();
  const index_t len = static_cast<index_t>(indices.size());
  shape[dim] = len;
  Tensor<T> out = Tensor<T>::empty(shape);
  index_t outer = 1, inner = 1;
  for (index_t d = 0; d < dim; ++d) outer *= x.shape()[d];
  for (index_t d = dim + 1; d < x.dim(); ++d) inner *= x.shape()[d];
  const index_t n = x.shape()[dim];
  for (index_t o = 0; o < outer; ++o)
    for (index_t j = 0; j < len; ++j)
      std::copy_n(x.data() + (o * n + indices[j]) * inner, inner, out.data() + (o * len + j) * inner);
  return out;
}

/// Adds g's rows into `into` at rows indices[k] along `dim` (repeats accumulate).
template <std::floating_point T>
void index_add(Tensor<T>& into, index_t dim, const std::vector<index_t>& indices, const Tensor<T>& g) {
  index_t outer = 1, inner = 1;
  for (index_t d = 0; d < dim; ++d) outer *= into.shape()[d];
  for (index_t d = dim + 1; d < into.dim(); ++d) inner *= into.shape()[d];
  const index_t n = into.shape()[dim], len = static_cast<index_t>(indices.size());
  for (index_t o = 0; o < outer; ++o)
    for (index_t j = 0; j < len; ++j) {
      T* dst = into.data() + (o * n + indices[j]) * inner;
      const T* src = g.data() + (o * len + j) * inner;
      for (index_t i = 0; i < inner; ++i) dst[i] += src[i];
    }
}

/// Concatenation along `dim`; all other sizes must agree (checked by the caller).
/// `get(x)` maps an element of `xs` to its tensor.
template <std::floating_point T, class Range, class Get>
Tensor<T> concat(const Range& xs, index_t dim, Get get) {
  const Shape& first = get(*xs.begin()).shape();
  index_t total = 0, outer = 1, inner = 1;
  for (const auto& x : xs) total += get(x).shape()[dim];
  for (index_t d = 0; d < dim; ++d) outer *= first[d];
  for (index_t d = dim + 1; d < static_cast<index_t>(first.size()); ++d) inner *= first[d];
  Shape shape = first;
  shape[dim] = total;
  Tensor<T> out = Tensor<T>::empty(shape);
  for (index_t o = 0; o < outer; ++o) {
    index_t pos = 0;
    for (const auto& x : xs) {
      const Tensor<T>& t = get(x);
      const index_t n = t.shape()[dim];
      std::copy_n(t.data() + o * n * inner, n * inner, out.data() + (o * total + pos) * inner);
      pos += n;
    }
  }
  return out;
}

template <std::floating_point T>
Tensor<T> concat(const std::vector<const Tensor<T>*>& xs, index_t dim) {
  return concat<T>(xs, dim, [](const Tensor<T>* t) -> const Tensor<T>& { return *t; });
}

}  // namespace fec::kernels
