// fec/kernels/elementwise.hpp: element-wise maps with NumPy broadcasting, and sum_to,
// the reduction that undoes a broadcast (the backward of every broadcasting op).
//
// Broadcast loops first coalesce dimensions that can be walked as one (same stride
// pattern in both inputs), so the common cases — same shape, scalar, per-channel bias —
// run as one or two flat loops. No autograd here: these are the raw kernels.
#pragma once

#include <array>
#include <vector>

#include "fec/core/parallel.hpp"
#include "fec/core/tensor.hpp"

namespace fec::kernels {

namespace detail {

/// Output shape with per-input strides, adjacent dimensions merged where possible.
struct BroadcastLoop {
  Shape shape;                // coalesced output shape (rank >= 1)
  std::array<Shape, 2> strides;  // per input, in elements (0 on broadcast dims)
};

inline BroadcastLoop make_broadcast_loop(const Shape& out, const Shape& a, const Shape& b) {
  const Shape sa = broadcast_strides(a, out), sb = broadcast_strides(b, out);
  BroadcastLoop loop;
  for (std::size_t i = 0; i < out.size(); ++i) {
    if (out[i] == 1) continue;  // size-1 dims contribute nothing to the walk
    if (!loop.shape.empty()) {
      const index_t n = out[i];
      if (loop.strides[0].back() == sa[i] * n && loop.strides[1].back() == sb[i] * n) {
        loop.shape.back() *= n;
        loop.strides[0].back() = sa[i];
        loop.strides[1].back() = sb[i];
        continue;
      }
    }
    loop.shape.push_back(out[i]);
    loop.strides[0].push_back(sa[i]);
    loop.strides[1].push_back(sb[i]);
  }
  if (loop.shape.empty()) loop = {{1}, {Shape{0}, Shape{0}}};
  return loop;
}

/// Visits the coalesced loop: inner(out_offset, a_offset, b_offset, n, a_step, b_step) is
/// called for every run of the innermost dimension. Rows are split across threads.
template <class Inner>
void walk(const BroadcastLoop& loop, Inner&& inner) {
  const index_t rank = static_cast<index_t>(loop.shape.size());
  const index_t n_inner = loop.shape.back();
  const index_t a_step = loop.strides[0].back(), b_step = loop.strides[1].back();
  index_t rows = 1;
  for (index_t d = 0; d + 1 < rank; ++d) rows *= loop.shape[d];
  const index_t grain = std::max<index_t>(1, 16384 / std::max<index_t>(n_inner, 1));
  parallel_for(0, rows, grain, [&](index_t lo, index_t hi) {
    for (index_t row = lo; row < hi; ++row) {
      index_t rem = row, ao = 0, bo = 0;
      for (index_t d = rank - 2; d >= 0; --d) {
        const index_t i = rem % loop.shape[d];
        rem /= loop.shape[d];
        ao += i * loop.strides[0][d];
        bo += i * loop.strides[1][d];
      }
      inner(row * n_inner, ao, bo, n_inner, a_step, b_step);
    }
  });
}

}  // namespace detail

/// out[i] = f(a[i]) for every element.
template <std::floating_point T, class F>
Tensor<T> map(const Tensor<T>& a, F f) {
  Tensor<T> out = Tensor<T>::empty(a.shape());
  const T* pa = a.data();
  T* po = out.data();
  parallel_for(0, a.numel(), 32768, [&](index_t lo, index_t hi) {
    for (index_t i = lo; i < hi; ++i) po[i] = f(pa[i]);
  });
  return out;
}

/// out = f(a, b) with broadcasting; `call` names the public op in shape errors.
template <std::floating_point T, class F>
Tensor<T> zip(const Tensor<T>& a, const Tensor<T>& b, F f, const char* call) {
  const Shape shape = broadcast_shapes(a.shape(), b.shape(), call);
  Tensor<T> out = Tensor<T>::empty(shape);
  if (out.numel() == 0) return out;
  const T* pa = a.data();
  const T* pb = b.data();
  T* po = out.data();
  if (a.shape() == b.shape()) {  // the common case: one flat loop
    parallel_for(0, out.numel(), 32768, [&](index_t lo, index_t hi) {
      for (index_t i = lo; i < hi; ++i) po[i] = f(pa[i], pb[i]);
    });
    return out;
  }
  const auto loop = detail::make_broadcast_loop(shape, a.shape(), b.shape());
  detail::walk(loop, [&](index_t oo, index_t ao, index_t bo, index_t n, index_t as, index_t bs) {
    T* o = po + oo;
    const T* x = pa + ao;
    const T* y = pb + bo;
    if (as == 1 && bs == 1)
      for (index_t i = 0; i < n; ++i) o[i] = f(x[i], y[i]);
    else if (as == 1 && bs == 0)
      for (index_t i = 0; i < n; ++i) o[i] = f(x[i], *y);
    else if (as == 0 && bs == 1)
      for (index_t i = 0; i < n; ++i) o[i] = f(*x, y[i]);
    else
      for (index_t i = 0; i < n; ++i) o[i] = f(x[i * as], y[i * bs]);
  });
  return out;
}

/// The sum of x[0, n) (times y[0, n) element-wise when y is given) in a fixed order that
/// vectorizes: 16 running partial sums (lane j adds elements j, j + 16, ...), added in lane
/// order, then the tail. The order is the source's, so the bits do not depend on the ISA.
template <std::floating_point T>
T lane_sum(const T* x, index_t n, const T* y = nullptr) {
  constexpr index_t kLanes = 16;
  T acc[kLanes] = {};
  index_t i = 0;
  if (y)
    for (; i + kLanes <= n; i += kLanes)
      for (index_t j = 0; j < kLanes; ++j) acc[j] += x[i + j] * y[i + j];
  else
    for (; i + kLanes <= n; i += kLanes)
      for (index_t j = 0; j < kLanes; ++j) acc[j] += x[i + j];
  T s = 0;
  for (index_t j = 0; j < kLanes; ++j) s += acc[j];
  for (; i < n; ++i) s += y ? x[i] * y[i] : x[i];
  return s;
}

/// Sums `g` (of a broadcast shape) down to `shape`, the shape it was broadcast from.
/// Threads split the output (its kept rows, and columns when there are few rows); each output
/// element adds its contributions in g's row order (a row's own elements summed by lane_sum),
/// so the result is bitwise the same for any thread count.
template <std::floating_point T>
Tensor<T> sum_to(const Tensor<T>& g, const Shape& shape) {
  if (g.shape() == shape) return g;
  FEC_CHECK(broadcast_shapes(shape, g.shape(), "sum_to()") == g.shape(), ShapeError,
            "sum_to(): ", to_string(shape), " does not broadcast to ", to_string(g.shape()));
  Tensor<T> out = Tensor<T>::zeros(shape);
  if (g.numel() == 0) return out;
  // Walk g with the target's broadcast strides; stride 0 dims accumulate. The leading dims
  // (all but the innermost run of n) are either kept (output stride != 0) or summed over.
  const auto loop = detail::make_broadcast_loop(g.shape(), shape, g.shape());
  const index_t rank = static_cast<index_t>(loop.shape.size());
  const index_t n = loop.shape.back();
  const index_t os = loop.strides[0].back();
  Shape kept, kept_out, kept_g, summed, summed_g;  // sizes and strides (output, g)
  index_t g_stride = n, kept_rows = 1, summed_rows = 1;
  for (index_t d = rank - 2; d >= 0; --d) {
    if (loop.strides[0][d] != 0) {
      kept.insert(kept.begin(), loop.shape[d]);
      kept_out.insert(kept_out.begin(), loop.strides[0][d]);
      kept_g.insert(kept_g.begin(), g_stride);
      kept_rows *= loop.shape[d];
    } else {
      summed.insert(summed.begin(), loop.shape[d]);
      summed_g.insert(summed_g.begin(), g_stride);
      summed_rows *= loop.shape[d];
    }
    g_stride *= loop.shape[d];
  }
  // Few kept rows (a bias gradient: one): split the columns too.
  const index_t chunks = (os != 0 && kept_rows < 8) ? std::clamp<index_t>(n / 256, 1, 8) : 1;
  const index_t chunk = (n + chunks - 1) / chunks;
  T* po = out.data();
  const T* pg = g.data();
  auto offset = [](index_t index, const Shape& sizes, const Shape& strides) {
    index_t off = 0;
    for (index_t d = static_cast<index_t>(sizes.size()) - 1; d >= 0; --d) {
      off += (index % sizes[d]) * strides[d];
      index /= sizes[d];
    }
    return off;
  };
  parallel_for(0, kept_rows * chunks, std::max<index_t>(1, 32768 / std::max<index_t>(summed_rows * chunk, 1)),
               [&](index_t lo, index_t hi) {
    for (index_t task = lo; task < hi; ++task) {
      const index_t k = task / chunks, i0 = (task % chunks) * chunk, i1 = std::min(n, i0 + chunk);
      T* o = po + offset(k, kept, kept_out);
      const T* gk = pg + offset(k, kept, kept_g);
      for (index_t r = 0; r < summed_rows; ++r) {
        const T* x = gk + offset(r, summed, summed_g);
        if (os == 0) {
          *o += lane_sum(x, n);
        } else if (os == 1) {  // contiguous: the loop vectorizes
          for (index_t i = i0; i < i1; ++i) o[i] += x[i];
        } else {
          for (index_t i = i0; i < i1; ++i) o[i * os] += x[i];
        }
      }
    }
  });
  return out;
}

/// a += b in place, same shape.
template <std::floating_point T>
void add_inplace(Tensor<T>& a, const Tensor<T>& b) {
  FEC_CHECK(a.shape() == b.shape(), ShapeError, "add_inplace(): shapes differ: ",
            to_string(a.shape()), " and ", to_string(b.shape()));
  T* pa = a.data();
  const T* pb = b.data();
  parallel_for(0, a.numel(), 32768, [&](index_t lo, index_t hi) {
    for (index_t i = lo; i < hi; ++i) pa[i] += pb[i];
  });
}

}  // namespace fec::kernels

namespace fec::kernels {

/// Copies `x` into a new tensor of the broadcast shape `shape` (x must broadcast to it).
template <std::floating_point T>
Tensor<T> broadcast_to(const Tensor<T>& x, const Shape& shape) {
  FEC_CHECK(broadcast_shapes(x.shape(), shape, "broadcast_to()") == shape, ShapeError,
            "broadcast_to(): ", to_string(x.shape()), " does not broadcast to ", to_string(shape));
  if (x.shape() == shape) return x.clone();
  Tensor<T> out = Tensor<T>::empty(shape);
  if (out.numel() == 0) return out;
  const auto loop = detail::make_broadcast_loop(shape, x.shape(), shape);
  const T* px = x.data();
  T* po = out.data();
  detail::walk(loop, [&](index_t oo, index_t xo, index_t, index_t n, index_t xs, index_t) {
    for (index_t i = 0; i < n; ++i) po[oo + i] = px[xo + i * xs];
  });
  return out;
}

}  // namespace fec::kernels
