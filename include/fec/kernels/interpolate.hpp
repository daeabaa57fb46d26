// fec/kernels/interpolate.hpp: source-index rules and the (bi/tri)linear kernel of
// interpolation on raw buffers, no autograd. Rules are PyTorch's CPU kernels
// (aten/src/ATen/native/UpSample.h):
// - scale: with align_corners, (in - 1) / (out - 1) (0 for one output); otherwise
//   1 / scale_factor when a scale factor is passed on, else in / out.
// - nearest: min(floor(o * scale), in - 1) with a float scale (kernels/pool.hpp's
//   nearest_source_indices); nearest-exact: min(floor((o + 0.5) * scale), in - 1).
// - linear: source x = scale * o (align_corners) or max(scale * (o + 0.5) - 0.5, 0);
//   taps i0 = floor(x), i1 = min(i0 + 1, in - 1), weights 1 - l and l with l = x - i0,
//   computed in the tensor's type; equal sizes copy.
// The linear kernel is separable over (depth, height, width); a dimension that is not
// resampled (the size-1 leading ones of 1-D / 2-D inputs) has one tap of weight 1. It runs
// in parallel over the N * C planes: each output and input-gradient element has one writer.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "fec/core/parallel.hpp"
#include "fec/kernels/pool.hpp"

namespace fec::kernels {

/// Source index of each of `out` nearest-exact outputs over `in` inputs (torch's
/// 'nearest-exact': pixel centres, floor((o + 0.5) * scale) with the float scale of
/// nearest_source_indices); scale_factor <= 0 means "from the sizes".
inline std::vector<index_t> nearest_exact_source_indices(index_t in, index_t out, double scale_factor) {
  std::vector<index_t> idx(static_cast<std::size_t>(out));
  const float scale = scale_factor > 0 ? static_cast<float>(1.0 / scale_factor)
                                       : static_cast<float>(in) / static_cast<float>(out);
  for (index_t o = 0; o < out; ++o)
    idx[o] = std::min(static_cast<index_t>(std::floor(static_cast<float>((static_cast<double>(o) + 0.5) * scale))),
                      in - 1);
  return idx;
}

/// Two taps per output along each dimension: y = w0 * x[i0] + w1 * x[i1].
template <class T>
struct LinearMaps {
  std::array<std::vector<index_t>, 3> i0, i1;
  std::array<std::vector<T>, 3> w0, w1;
  std::array<int, 3> taps{1, 1, 1};  // 1 for a dimension that is not resampled
};

/// Fills dimension d of `m` for `in` -> `out` linear interpolation (see the header comment);
/// scale_factor <= 0 means "from the sizes".
template <class T>
void linear_taps(LinearMaps<T>& m, int d, index_t in, index_t out, bool align_corners, double scale_factor) {
  const T ratio = align_corners ? (out > 1 ? static_cast<T>(in - 1) / static_cast<T>(out - 1) : T(0))
                  : scale_factor > 0 ? static_cast<T>(1.0 / scale_factor)
                                     : static_cast<T>(in) / static_cast<T>(out);
  m.taps[d] = 2;
  m.i0[d].resize(static_cast<std::size_t>(out));
  m.i1[d].resize(static_cast<std::size_t>(out));
  m.w0[d].resize(static_cast<std::size_t>(out));
  m.w1[d].resize(static_cast<std::size_t>(out));
  for (index_t o = 0; o < out; ++o) {
    if (in == out) {
      m.i0[d][o] = m.i1[d][o] = o;
      m.w0[d][o] = T(1);
      m.w1[d][o] = T(0);
      continue;
    }
    T x = align_corners ? ratio * static_cast<T>(o) : ratio * (static_cast<T>(o) + T(0.5)) - T(0.5);
    if (x < T(0)) x = T(0);
    const index_t j = std::min(static_cast<index_t>(x), in - 1);
    const T l = std::clamp(x - static_cast<T>(j), T(0), T(1));
    m.i0[d][o] = j;
    m.i1[d][o] = j + (j < in - 1 ? 1 : 0);
    m.w0[d][o] = T(1) - l;
    m.w1[d][o] = l;
  }
}

/// One tap of weight 1 for a dimension of size 1 that is not resampled.
template <class T>
void identity_taps(LinearMaps<T>& m, int d) {
  m.taps[d] = 1;
  m.i0[d] = m.i1[d] = {0};
  m.w0[d] = {T(1)};
  m.w1[d] = {T(0)};
}

/// y [planes, out] = separable linear interpolation of x [planes, in].
template <class T>
void linear_interpolate_forward(const PoolGeometry& g, const LinearMaps<T>& m, const T* x, T* y) {
  const index_t ip = g.in_plane(), op = g.out_plane(), H = g.in[1], W = g.in[2];
  const int ka = m.taps[0], kb = m.taps[1], kc = m.taps[2];
  parallel_for(0, g.planes, std::max<index_t>(1, 16384 / std::max<index_t>(op * ka * kb * kc, 1)),
               [&](index_t p0, index_t p1) {
    for (index_t p = p0; p < p1; ++p) {
      const T* xp = x + p * ip;
      T* yp = y + p * op;
      for (index_t a = 0; a < g.out[0]; ++a) {
        const index_t ia[2] = {m.i0[0][a], m.i1[0][a]};
        const T wa[2] = {m.w0[0][a], m.w1[0][a]};
        for (index_t b = 0; b < g.out[1]; ++b) {
          const index_t ib[2] = {m.i0[1][b], m.i1[1][b]};
          const T wb[2] = {m.w0[1][b], m.w1[1][b]};
          T* dst = yp + (a * g.out[1] + b) * g.out[2];
          for (index_t c = 0; c < g.out[2]; ++c) {
            const index_t c0 = m.i0[2][c], c1 = m.i1[2][c];
            const T w0 = m.w0[2][c], w1 = m.w1[2][c];
            T acc = 0;
            for (int ta = 0; ta < ka; ++ta) {
              T row_acc = 0;
              for (int tb = 0; tb < kb; ++tb) {
                const T* row = xp + (ia[ta] * H + ib[tb]) * W;
                row_acc += wb[tb] * (kc == 2 ? w0 * row[c0] + w1 * row[c1] : row[c0]);
              }
              acc += wa[ta] * row_acc;
            }
            dst[c] = acc;
          }
        }
      }
    }
  });
}

/// dx [planes, in] (overwritten) = the adjoint: each output gradient spread over its taps.
template <class T>
void linear_interpolate_backward(const PoolGeometry& g, const LinearMaps<T>& m, const T* dy, T* dx) {
  const index_t ip = g.in_plane(), op = g.out_plane(), H = g.in[1], W = g.in[2];
  const int ka = m.taps[0], kb = m.taps[1], kc = m.taps[2];
  parallel_for(0, g.planes, std::max<index_t>(1, 16384 / std::max<index_t>(ip + op * ka * kb * kc, 1)),
               [&](index_t p0, index_t p1) {
    for (index_t p = p0; p < p1; ++p) {
      T* dxp = dx + p * ip;
      std::fill_n(dxp, ip, T(0));
      const T* dyp = dy + p * op;
      for (index_t a = 0; a < g.out[0]; ++a) {
        const index_t ia[2] = {m.i0[0][a], m.i1[0][a]};
        const T wa[2] = {m.w0[0][a], m.w1[0][a]};
        for (index_t b = 0; b < g.out[1]; ++b) {
          const index_t ib[2] = {m.i0[1][b], m.i1[1][b]};
          const T wb[2] = {m.w0[1][b], m.w1[1][b]};
          const T* src = dyp + (a * g.out[1] + b) * g.out[2];
          for (int ta = 0; ta < ka; ++ta)
            for (int tb = 0; tb < kb; ++tb) {
              T* row = dxp + (ia[ta] * H + ib[tb]) * W;
              const T wab = wa[ta] * wb[tb];
              for (index_t c = 0; c < g.out[2]; ++c) {
                const T v = wab * src[c];
                row[m.i0[2][c]] += m.w0[2][c] * v;
                if (kc == 2) row[m.i1[2][c]] += m.w1[2][c] * v;
              }
            }
        }
      }
    }
  });
}

}  // namespace fec::kernels
