// fec/kernels/layout.hpp: copies that change layout: permute, slice (with step),
// concat along a dimension, index_select, and their scatter counterparts for backward.
#pragma once

#include <algorithm>
#include <iterator>
#include <numeric>
#include <vector>

#include "fec/core/parallel.hpp"
#include "fec/core/tensor.hpp"
#include "fec/kernels/reduce.hpp"  // reduce_view: the [outer, n, inner] view around a dimension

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

namespace detail {

/// Items of `per_item` elements per parallel task: about 16K elements, at least one item.
inline index_t copy_grain(index_t per_item) { return std::max<index_t>(1, 16384 / std::max<index_t>(per_item, 1)); }

/// Calls row(o, j) for every o < outer, j < len, split across threads by (o, j) rows of
/// `inner` elements. Each row writes its own output elements, so any split gives the same bits.
template <class Row>
void for_each_row(index_t outer, index_t len, index_t inner, Row&& row) {
  parallel_for(0, outer * len, copy_grain(inner), [&](index_t lo, index_t hi) {
    for (index_t r = lo; r < hi; ++r) row(r / len, r % len);
  });
}

}  // namespace detail

/// Elements start, start+step, ... (< end) along `dim`; a strided copy.
template <std::floating_point T>
Tensor<T> slice(const Tensor<T>& x, index_t dim, index_t start, index_t end, index_t step) {
  Shape shape = x.shape();
  const index_t len = end > start ? (end - start + step - 1) / step : 0;
  shape[dim] = len;
  Tensor<T> out = Tensor<T>::empty(shape);
  const auto v = reduce_view(x.shape(), dim);
  const T* px = x.data();
  T* po = out.data();
  detail::for_each_row(v.outer, len, v.inner, [&](index_t o, index_t j) {
    std::copy_n(px + (o * v.n + start + j * step) * v.inner, v.inner, po + (o * len + j) * v.inner);
  });
  return out;
}

/// Adds `g` (a slice's gradient) into `into` at the slice's positions (distinct for step > 0,
/// so rows never share an element).
template <std::floating_point T>
void slice_scatter_add(Tensor<T>& into, const Tensor<T>& g, index_t dim, index_t start, index_t step) {
  const auto v = reduce_view(into.shape(), dim);
  const index_t len = g.shape()[dim];
  T* pi = into.data();
  const T* pg = g.data();
  detail::for_each_row(v.outer, len, v.inner, [&](index_t o, index_t j) {
    T* dst = pi + (o * v.n + start + j * step) * v.inner;
    const T* src = pg + (o * len + j) * v.inner;
    for (index_t i = 0; i < v.inner; ++i) dst[i] += src[i];
  });
}

/// Rows indices[k] of `x` along `dim`, in order (indices may repeat).
template <std::floating_point T>
Tensor<T> index_select(const Tensor<T>& x, index_t dim, const std::vector<index_t>& indices) {
  Shape shape = x.shape();
  const index_t len = static_cast<index_t>(indices.size());
  shape[dim] = len;
  Tensor<T> out = Tensor<T>::empty(shape);
  const auto v = reduce_view(x.shape(), dim);
  const T* px = x.data();
  T* po = out.data();
  detail::for_each_row(v.outer, len, v.inner, [&](index_t o, index_t j) {
    std::copy_n(px + (o * v.n + indices[j]) * v.inner, v.inner, po + (o * len + j) * v.inner);
  });
  return out;
}

/// Adds g's rows into `into` at rows indices[k] along `dim` (repeats accumulate, in k order).
/// Threads split the [outer, inner] columns, each adding every k for its own columns, so the
/// order of the sums, and the bits, do not depend on the thread count.
template <std::floating_point T>
void index_add(Tensor<T>& into, index_t dim, const std::vector<index_t>& indices, const Tensor<T>& g) {
  const auto v = reduce_view(into.shape(), dim);
  const index_t len = static_cast<index_t>(indices.size());
  T* pi = into.data();
  const T* pg = g.data();
  parallel_for(0, v.outer * v.inner, detail::copy_grain(len),
               [&](index_t lo, index_t hi) {
                 while (lo < hi) {  // one outer slab's column range at a time
                   const index_t o = lo / v.inner, i0 = lo % v.inner;
                   const index_t i1 = std::min(v.inner, i0 + (hi - lo));
                   for (index_t j = 0; j < len; ++j) {
                     T* dst = pi + (o * v.n + indices[j]) * v.inner;
                     const T* src = pg + (o * len + j) * v.inner;
                     for (index_t i = i0; i < i1; ++i) dst[i] += src[i];
                   }
                   lo += i1 - i0;
                 }
               });
}

/// Concatenation along `dim`; all other sizes must agree (checked by the caller).
/// `get(x)` maps an element of `xs` to its tensor.
template <std::floating_point T, class Range, class Get>
Tensor<T> concat(const Range& xs, index_t dim, Get get) {
  const Shape& first = get(*xs.begin()).shape();
  const index_t pieces = static_cast<index_t>(std::size(xs));
  index_t total = 0, outer = 1, inner = 1;
  for (const auto& x : xs) total += get(x).shape()[dim];
  for (index_t d = 0; d < dim; ++d) outer *= first[d];
  for (index_t d = dim + 1; d < static_cast<index_t>(first.size()); ++d) inner *= first[d];
  Shape shape = first;
  shape[dim] = total;
  Tensor<T> out = Tensor<T>::empty(shape);
  // One (outer row, piece) copy per task item; a task finds where its first piece starts
  // along dim once and walks on from there (no allocation: see ops::concat).
  auto piece = [&](index_t p) -> const Tensor<T>& { return get(*(std::begin(xs) + p)); };
  T* po = out.data();
  parallel_for(0, outer * pieces, detail::copy_grain(total * inner / std::max<index_t>(pieces, 1)),
               [&](index_t lo, index_t hi) {
                 index_t pos = 0;
                 for (index_t p = 0; p < lo % pieces; ++p) pos += piece(p).shape()[dim];
                 for (index_t r = lo; r < hi; ++r) {
                   const index_t o = r / pieces, p = r % pieces;
                   if (p == 0) pos = 0;
                   const Tensor<T>& t = piece(p);
                   const index_t n = t.shape()[dim];
                   std::copy_n(t.data() + o * n * inner, n * inner, po + (o * total + pos) * inner);
                   pos += n;
                 }
               });
  return out;
}

template <std::floating_point T>
Tensor<T> concat(const std::vector<const Tensor<T>*>& xs, index_t dim) {
  return concat<T>(xs, dim, [](const Tensor<T>* t) -> const Tensor<T>& { return *t; });
}

}  // namespace fec::kernels
