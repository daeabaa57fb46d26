// fec/kernels/pad.hpp: padding on raw contiguous buffers, no autograd. A padding is a
// source map per padded dimension: output position o along dimension d reads input
// position source[d][o], or the fill value where that is -1 (constant padding). Reflect,
// replicate, circular and constant padding (including negative amounts, which crop) are
// all such maps (ops/pad.hpp builds them with torch.nn.functional.pad's rules), so one
// gather gives the forward and one scatter-add its adjoint. The unpadded leading
// dimensions are `planes` independent volumes, run in parallel: each output and each
// input-gradient element has one writer, so results do not depend on the thread count.
#pragma once

#include <algorithm>
#include <vector>

#include "fec/core/parallel.hpp"
#include "fec/core/shape.hpp"

namespace fec::kernels {

/// The source maps of a padding: `planes` volumes of the padded dimensions `in` -> `out`
/// (outermost first), source[d][o] in [0, in[d]) or -1.
struct PadPlan {
  index_t planes = 1;
  std::vector<index_t> in, out;
  std::vector<std::vector<index_t>> source;

  std::size_t dims() const { return in.size(); }
  index_t in_volume() const { return volume(in, 0); }
  index_t out_volume() const { return volume(out, 0); }
  /// Product of sizes[d..]: the stride of dimension d - 1.
  static index_t volume(const std::vector<index_t>& sizes, std::size_t from) {
    index_t v = 1;
    for (std::size_t i = from; i < sizes.size(); ++i) v *= sizes[i];
    return v;
  }
};

namespace detail {

template <class T>
void pad_gather(const PadPlan& p, std::size_t d, const T* x, T* y, T value) {
  const std::vector<index_t>& src = p.source[d];
  const index_t n = p.out[d];
  if (d + 1 == p.dims()) {
    for (index_t o = 0; o < n; ++o) y[o] = src[o] < 0 ? value : x[src[o]];
    return;
  }
  const index_t ys = PadPlan::volume(p.out, d + 1), xs = PadPlan::volume(p.in, d + 1);
  for (index_t o = 0; o < n; ++o) {
    if (src[o] < 0) std::fill_n(y + o * ys, ys, value);
    else pad_gather(p, d + 1, x + src[o] * xs, y + o * ys, value);
  }
}

template <class T>
void pad_scatter(const PadPlan& p, std::size_t d, const T* dy, T* dx) {
  const std::vector<index_t>& src = p.source[d];
  const index_t n = p.out[d];
  if (d + 1 == p.dims()) {
    for (index_t o = 0; o < n; ++o)
      if (src[o] >= 0) dx[src[o]] += dy[o];
    return;
  }
  const index_t ys = PadPlan::volume(p.out, d + 1), xs = PadPlan::volume(p.in, d + 1);
  for (index_t o = 0; o < n; ++o)
    if (src[o] >= 0) pad_scatter(p, d + 1, dy + o * ys, dx + src[o] * xs);
}

}  // namespace detail

/// y [planes, out...] = x [planes, in...] read through the plan's source maps (`value`
/// where a map says -1).
template <class T>
void pad_forward(const PadPlan& p, const T* x, T value, T* y) {
  const index_t ip = p.in_volume(), op = p.out_volume();
  if (op == 0) return;
  parallel_for(0, p.planes, std::max<index_t>(1, 16384 / std::max<index_t>(op, 1)), [&](index_t p0, index_t p1) {
    for (index_t q = p0; q < p1; ++q) detail::pad_gather(p, 0, x + q * ip, y + q * op, value);
  });
}

/// dx [planes, in...] (overwritten) = the adjoint of pad_forward applied to dy: each output
/// gradient is added onto the input element it was read from.
template <class T>
void pad_backward(const PadPlan& p, const T* dy, T* dx) {
  const index_t ip = p.in_volume(), op = p.out_volume();
  parallel_for(0, p.planes, std::max<index_t>(1, 16384 / std::max<index_t>(ip + op, 1)), [&](index_t p0, index_t p1) {
    for (index_t q = p0; q < p1; ++q) {
      std::fill_n(dx + q * ip, ip, T(0));
      if (op > 0) detail::pad_scatter(p, 0, dy + q * op, dx + q * ip);
    }
  });
}

}  // namespace fec::kernels
