// fec/kernels/im2col.hpp: the geometry of a convolution and the column transforms it is
// lowered with (Caffe's im2col / vol2col and their adjoints col2im / col2vol).
//
// One geometry covers 1-, 2- and 3-D convolutions: spatial extents are (depth, height,
// width) and a 1-D or 2-D convolution uses size-1 leading dimensions with kernel 1,
// stride 1, padding 0, dilation 1, which costs nothing in the loops below (their ranges
// have one element). Output size per dimension follows torch.nn.Conv*d:
//   out = floor((in + 2 p - d (k - 1) - 1) / s) + 1.
// The column buffer of one sample is [C_in * kd * kh * kw, OD * OH * OW], row-major, rows
// ordered (channel, kd, kh, kw) like the flattened weight [C_out, C_in/groups, kd, kh, kw],
// so a group's rows are contiguous and the convolution is W_g (C_out/g x K) * col_g. The
// transforms take a range of output positions, so that a large plane is lowered in blocks:
// whole output rows in the forward (a block that stays in cache while the GEMM reads it),
// any positions in the backward (a workspace under conv_workspace_limit()).
#pragma once

#include <algorithm>
#include <array>
#include <cstring>

#include "fec/core/parallel.hpp"
#include "fec/core/shape.hpp"

namespace fec::kernels {

/// Extents of a convolution with up to three spatial dimensions (depth, height, width).
struct ConvGeometry {
  index_t batch = 1;
  index_t in_channels = 1;
  index_t out_channels = 1;
  index_t groups = 1;
  std::array<index_t, 3> in{1, 1, 1};
  std::array<index_t, 3> out{1, 1, 1};
  std::array<index_t, 3> kernel{1, 1, 1};
  std::array<index_t, 3> stride{1, 1, 1};
  std::array<index_t, 3> padding{0, 0, 0};
  std::array<index_t, 3> dilation{1, 1, 1};

  index_t in_plane() const { return in[0] * in[1] * in[2]; }
  index_t out_plane() const { return out[0] * out[1] * out[2]; }
  index_t kernel_volume() const { return kernel[0] * kernel[1] * kernel[2]; }
  /// Rows of one group's column block (= columns of one group's weight matrix).
  index_t group_k() const { return in_channels / groups * kernel_volume(); }
  /// A 1x1(x1) kernel with stride 1 and no padding: the column buffer is the input itself.
  bool is_pointwise() const {
    for (int d = 0; d < 3; ++d)
      if (kernel[d] != 1 || stride[d] != 1 || padding[d] != 0) return false;
    return true;
  }
};

/// floor((in + 2p - d(k-1) - 1) / s) + 1, or 0 when the dilated kernel does not fit the
/// padded input.
inline index_t conv_output_size(index_t in, index_t kernel, index_t stride, index_t padding, index_t dilation) {
  const index_t span = in + 2 * padding - dilation * (kernel - 1) - 1;
  return span < 0 ? 0 : span / stride + 1;
}

namespace detail {

/// The range [lo, hi) of output positions o whose input position o*s + offset lies in [0, n).
inline std::pair<index_t, index_t> valid_range(index_t out, index_t n, index_t stride, index_t offset) {
  const index_t lo = offset >= 0 ? 0 : (-offset + stride - 1) / stride;
  const index_t last = n - 1 - offset;  // o*s <= last
  const index_t hi = last < 0 ? 0 : std::min(out, last / stride + 1);
  return {std::min(lo, hi), hi};
}

/// Calls row_fn(at, src_row, off, a, b, lo, hi) for the output positions p in [p0, p1)
/// (p = (od * OH + oh) * OW + ow) of kernel tap (kd, kh, kw), one call per output row
/// (od, oh) they touch: the row's positions ow in [a, b) sit at column entries
/// at + (ow - a) of the block, src_row is the input row (id, ih) or null when that row is
/// padding, and src_row[ow*sw + off] is the tap's input for output ow, inside the row for
/// ow in [lo, hi). Whole rows have a = 0, b = OW; a block may start or end mid-row.
template <class T, class RowFn>
void for_each_tap_row(const ConvGeometry& g, index_t kd, index_t kh, index_t kw, index_t p0, index_t p1, T* plane,
                      RowFn&& row_fn) {
  const index_t D = g.in[0], H = g.in[1], W = g.in[2];
  const index_t OH = g.out[1], OW = g.out[2];
  if (p1 <= p0 || OW <= 0) return;
  const index_t off_w = kw * g.dilation[2] - g.padding[2];
  const auto [lo, hi] = valid_range(OW, W, g.stride[2], off_w);
  index_t r = p0 / OW, od = r / OH, oh = r % OH;  // (od, oh) advance with r: no division per row
  for (; r * OW < p1; ++r) {
    const index_t a = std::max<index_t>(p0 - r * OW, 0), b = std::min<index_t>(p1 - r * OW, OW);
    const index_t id = od * g.stride[0] - g.padding[0] + kd * g.dilation[0];
    const index_t ih = oh * g.stride[1] - g.padding[1] + kh * g.dilation[1];
    const bool inside = id >= 0 && id < D && ih >= 0 && ih < H;
    row_fn(r * OW + a - p0, inside ? plane + (id * H + ih) * W : nullptr, off_w, a, b, lo, hi);
    if (++oh == OH) {
      oh = 0;
      ++od;
    }
  }
}

}  // namespace detail

/// Output rows (od, oh) of one sample; a column block covers the positions [p0, p1) of
/// the sample's OD * OH * OW, usually whole rows [r0 * OW, r1 * OW).
inline index_t output_rows(const ConvGeometry& g) { return g.out[0] * g.out[1]; }

/// col [C_in * kvol, p1 - p0] <- one sample x [C_in, D, H, W] for the output positions
/// [p0, p1) (zero where the kernel reads padding). Parallel over column rows unless called
/// from a parallel region.
template <class T>
void vol2col(const ConvGeometry& g, const T* x, T* col, index_t p0, index_t p1) {
  const index_t kvol = g.kernel_volume(), P = p1 - p0, plane = g.in_plane();
  const index_t KH = g.kernel[1], KW = g.kernel[2], sw = g.stride[2];
  const index_t rows = g.in_channels * kvol;
  parallel_for(0, rows, std::max<index_t>(1, 32768 / std::max<index_t>(P, 1)), [&](index_t q0, index_t q1) {
    for (index_t q = q0; q < q1; ++q) {
      const index_t c = q / kvol, k = q % kvol;
      T* dst = col + q * P;
      detail::for_each_tap_row(g, k / (KH * KW), (k / KW) % KH, k % KW, p0, p1, x + c * plane,
                               [&](index_t at, const T* src, index_t off, index_t a, index_t b, index_t lo,
                                   index_t hi) {
                                 T* row = dst + at;  // row[o - a] is output ow = o
                                 if (!src) {
                                   std::fill_n(row, b - a, T(0));
                                   return;
                                 }
                                 const index_t vlo = std::clamp(lo, a, b), vhi = std::clamp(hi, vlo, b);
                                 std::fill_n(row, vlo - a, T(0));
                                 if (sw == 1) {
                                   std::copy(src + vlo + off, src + vhi + off, row + (vlo - a));
                                 } else {
                                   for (index_t o = vlo; o < vhi; ++o) row[o - a] = src[o * sw + off];
                                 }
                                 std::fill(row + (vhi - a), row + (b - a), T(0));
                               });
    }
  });
}

/// x [C_in, D, H, W] += the adjoint of vol2col(positions [p0, p1)) applied to col (sums
/// every tap's column entries back onto the input elements they were read from; padding
/// entries drop). Parallel over channels (each channel's plane has one writer).
template <class T>
void col2vol_add(const ConvGeometry& g, const T* col, T* x, index_t p0, index_t p1) {
  const index_t kvol = g.kernel_volume(), P = p1 - p0, plane = g.in_plane();
  const index_t KH = g.kernel[1], KW = g.kernel[2], sw = g.stride[2];
  parallel_for(0, g.in_channels, std::max<index_t>(1, 32768 / std::max<index_t>(kvol * P, 1)),
               [&](index_t c0, index_t c1) {
                 for (index_t c = c0; c < c1; ++c) {
                   T* xc = x + c * plane;
                   for (index_t k = 0; k < kvol; ++k) {
                     const T* srcrow = col + (c * kvol + k) * P;
                     detail::for_each_tap_row(g, k / (KH * KW), (k / KW) % KH, k % KW, p0, p1, xc,
                                              [&](index_t at, T* dst, index_t off, index_t a, index_t b,
                                                  index_t lo, index_t hi) {
                                                if (!dst) return;
                                                const T* s = srcrow + at;  // s[o - a] is output ow = o
                                                const index_t vlo = std::clamp(lo, a, b);
                                                const index_t vhi = std::clamp(hi, vlo, b);
                                                if (sw == 1) {
                                                  for (index_t o = vlo; o < vhi; ++o) dst[o + off] += s[o - a];
                                                } else {
                                                  for (index_t o = vlo; o < vhi; ++o) dst[o * sw + off] += s[o - a];
                                                }
                                              });
                   }
                 }
               });
}

}  // namespace fec::kernels
