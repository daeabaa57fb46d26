// fec/kernels/pool.hpp: pooling and nearest resampling on raw contiguous buffers, no
// autograd. Every kernel works on `planes` independent (depth, height, width) volumes
// (planes = N * C; 1-D and 2-D pooling use size-1 leading dimensions) and runs in
// parallel over planes, so each output and each input-gradient element has one writer.
//
// The window rules are PyTorch's CPU kernels (aten/src/ATen/native/cpu/*PoolKernel.cpp):
// - max pool: window [o*s - p, o*s - p + d(k-1)] clipped to the input, first maximum
//   wins, NaN propagates; the argmax (flat index in the plane) is kept for backward.
// - avg pool: window [o*s - p, min(o*s - p + k, in + p)), divisor its size before
//   clipping (count_include_pad) or after, or divisor_override; sum / divisor.
// - adaptive avg pool: bin i of B over L covers [floor(i L / B), ceil((i+1) L / B)),
//   output = sum / kd / kh / kw (the same division order as torch).
// - nearest: source index min(floor(o * scale), in - 1), scale = 1 / scale_factor when a
//   scale factor is given, else in / out, in float as torch.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <optional>
#include <vector>

#include "fec/core/parallel.hpp"
#include "fec/core/shape.hpp"

namespace fec::kernels {

/// Extents of a pooling window over `planes` volumes (depth, height, width).
struct PoolGeometry {
  index_t planes = 1;
  std::array<index_t, 3> in{1, 1, 1};
  std::array<index_t, 3> out{1, 1, 1};
  std::array<index_t, 3> kernel{1, 1, 1};
  std::array<index_t, 3> stride{1, 1, 1};
  std::array<index_t, 3> padding{0, 0, 0};
  std::array<index_t, 3> dilation{1, 1, 1};

  index_t in_plane() const { return in[0] * in[1] * in[2]; }
  index_t out_plane() const { return out[0] * out[1] * out[2]; }
};

/// torch's pooling_output_shape: floor (or ceil, with ceil_mode) of the window count, and in
/// ceil mode the last window must start inside the input or the left padding.
inline index_t pool_output_size(index_t in, index_t kernel, index_t stride, index_t padding, index_t dilation,
                                bool ceil_mode) {
  const index_t span = in + 2 * padding - dilation * (kernel - 1) - 1 + (ceil_mode ? stride - 1 : 0);
  if (span < 0) return 0;
  index_t out = span / stride + 1;
  if (ceil_mode && (out - 1) * stride >= in + padding) --out;
  return out;
}

namespace detail {

inline index_t pool_grain(index_t work_per_plane) {
  return std::max<index_t>(1, 16384 / std::max<index_t>(work_per_plane, 1));
}

/// Calls f(o, i0, i1) over the output volume: o is the flat output index and i0/i1 the
/// window's (unclipped) start and end per dimension, from start(d, od) / end(d, od).
template <class Start, class End, class F>
void for_each_window(const PoolGeometry& g, Start&& start, End&& end, F&& f) {
  index_t o = 0;
  std::array<index_t, 3> i0{}, i1{};
  for (index_t a = 0; a < g.out[0]; ++a) {
    i0[0] = start(0, a);
    i1[0] = end(0, a);
    for (index_t b = 0; b < g.out[1]; ++b) {
      i0[1] = start(1, b);
      i1[1] = end(1, b);
      for (index_t c = 0; c < g.out[2]; ++c, ++o) {
        i0[2] = start(2, c);
        i1[2] = end(2, c);
        f(o, i0, i1);
      }
    }
  }
}

}  // namespace detail

/// max_pool_forward without the argmax: each output row is the maximum of its window's input
/// rows, each of those a running maximum along the row, so the inner loops run over
/// contiguous outputs (vectorisable) instead of one window at a time.
template <class T>
void max_pool_values(const PoolGeometry& g, const T* x, T* y) {
  const index_t ip = g.in_plane(), op = g.out_plane();
  const index_t OW = g.out[2], IW = g.in[2];
  // Output column c reads input columns c * sw - pw + j * dw, j < kw, where they exist.
  parallel_for(0, g.planes, detail::pool_grain(op * g.kernel[0] * g.kernel[1] * g.kernel[2]), [&](index_t p0, index_t p1) {
    for (index_t p = p0; p < p1; ++p) {
      const T* xp = x + p * ip;
      T* yp = y + p * op;
      for (index_t a = 0; a < g.out[0]; ++a)
        for (index_t b = 0; b < g.out[1]; ++b) {
          T* yrow = yp + (a * g.out[1] + b) * OW;
          std::fill_n(yrow, OW, -std::numeric_limits<T>::infinity());
          for (index_t ka = 0; ka < g.kernel[0]; ++ka) {
            const index_t ia = a * g.stride[0] - g.padding[0] + ka * g.dilation[0];
            if (ia < 0 || ia >= g.in[0]) continue;
            for (index_t kb = 0; kb < g.kernel[1]; ++kb) {
              const index_t ib = b * g.stride[1] - g.padding[1] + kb * g.dilation[1];
              if (ib < 0 || ib >= g.in[1]) continue;
              const T* xrow = xp + (ia * g.in[1] + ib) * IW;
              for (index_t kc = 0; kc < g.kernel[2]; ++kc) {
                const index_t off = kc * g.dilation[2] - g.padding[2];  // input column = c * sw + off
                // Outputs whose input column lies inside the row: c_lo <= c < c_hi.
                const index_t c_lo = off >= 0 ? 0 : (-off + g.stride[2] - 1) / g.stride[2];
                const index_t c_hi = std::min(OW, IW - off > 0 ? (IW - off + g.stride[2] - 1) / g.stride[2] : 0);
                for (index_t c = c_lo; c < c_hi; ++c) {
                  const T v = xrow[c * g.stride[2] + off];
                  yrow[c] = (v > yrow[c] || v != v) ? v : yrow[c];  // a NaN wins and stays
                }
              }
            }
          }
        }
    }
  });
}

/// y [planes, out] = max over each dilated window of x [planes, in]; argmax (may be null)
/// gets the flat in-plane index of each maximum (for max_pool_backward). A NaN in a window
/// is its maximum, as in torch.
template <class T>
void max_pool_forward(const PoolGeometry& g, const T* x, T* y, index_t* argmax) {
  if (!argmax) {
    max_pool_values(g, x, y);
    return;
  }
  const index_t ip = g.in_plane(), op = g.out_plane();
  auto start = [&](int d, index_t o) {
    index_t i = o * g.stride[d] - g.padding[d];
    while (i < 0) i += g.dilation[d];
    return i;
  };
  auto end = [&](int d, index_t o) {
    return std::min(o * g.stride[d] - g.padding[d] + (g.kernel[d] - 1) * g.dilation[d] + 1, g.in[d]);
  };
  parallel_for(0, g.planes, detail::pool_grain(op * g.kernel[0] * g.kernel[1] * g.kernel[2]), [&](index_t p0, index_t p1) {
    for (index_t p = p0; p < p1; ++p) {
      const T* xp = x + p * ip;
      T* yp = y + p * op;
      index_t* ap = argmax + p * op;
      detail::for_each_window(g, start, end, [&](index_t o, const auto& i0, const auto& i1) {
        index_t best = (i0[0] * g.in[1] + i0[1]) * g.in[2] + i0[2];
        T m = -std::numeric_limits<T>::infinity();
        for (index_t a = i0[0]; a < i1[0]; a += g.dilation[0])
          for (index_t b = i0[1]; b < i1[1]; b += g.dilation[1]) {
            const index_t row = (a * g.in[1] + b) * g.in[2];
            for (index_t c = i0[2]; c < i1[2]; c += g.dilation[2]) {
              const T v = xp[row + c];
              if (v > m || std::isnan(v)) {
                m = v;
                best = row + c;
              }
            }
          }
        yp[o] = m;
        ap[o] = best;
      });
    }
  });
}

/// dx [planes, in] (overwritten) = dy routed to each window's argmax.
template <class T>
void max_pool_backward(const PoolGeometry& g, const T* dy, const index_t* argmax, T* dx) {
  const index_t ip = g.in_plane(), op = g.out_plane();
  parallel_for(0, g.planes, detail::pool_grain(ip + op), [&](index_t p0, index_t p1) {
    for (index_t p = p0; p < p1; ++p) {
      T* dxp = dx + p * ip;
      std::fill_n(dxp, ip, T(0));
      const T* dyp = dy + p * op;
      const index_t* ap = argmax + p * op;
      for (index_t o = 0; o < op; ++o) dxp[ap[o]] += dyp[o];
    }
  });
}

/// Options of average pooling beyond the window geometry.
struct AvgPoolMode {
  bool count_include_pad = true;
  std::optional<index_t> divisor_override;
};

namespace detail {

/// Calls f(o, lo, hi, divisor) for each average-pooling window (lo/hi clipped to the input).
template <class F>
void for_each_avg_window(const PoolGeometry& g, const AvgPoolMode& mode, F&& f) {
  auto start = [&](int d, index_t o) { return o * g.stride[d] - g.padding[d]; };
  auto end = [&](int d, index_t o) {
    return std::min(o * g.stride[d] - g.padding[d] + g.kernel[d], g.in[d] + g.padding[d]);
  };
  for_each_window(g, start, end, [&](index_t o, std::array<index_t, 3> lo, std::array<index_t, 3> hi) {
    index_t padded = 1, inside = 1;
    for (int d = 0; d < 3; ++d) {
      padded *= hi[d] - lo[d];
      lo[d] = std::max<index_t>(lo[d], 0);
      hi[d] = std::min(hi[d], g.in[d]);
      inside *= std::max<index_t>(hi[d] - lo[d], 0);
    }
    const index_t divisor = mode.divisor_override ? *mode.divisor_override : mode.count_include_pad ? padded : inside;
    f(o, lo, hi, inside == 0 ? index_t(0) : divisor);
  });
}

}  // namespace detail

/// y [planes, out] = window sums of x [planes, in] / divisor (0 for a window that lies
/// wholly in the padding, as torch).
template <class T>
void avg_pool_forward(const PoolGeometry& g, const AvgPoolMode& mode, const T* x, T* y) {
  const index_t ip = g.in_plane(), op = g.out_plane();
  parallel_for(0, g.planes, detail::pool_grain(op * g.kernel[0] * g.kernel[1] * g.kernel[2]), [&](index_t p0, index_t p1) {
    for (index_t p = p0; p < p1; ++p) {
      const T* xp = x + p * ip;
      T* yp = y + p * op;
      detail::for_each_avg_window(g, mode, [&](index_t o, const auto& lo, const auto& hi, index_t divisor) {
        if (divisor == 0) {
          yp[o] = T(0);
          return;
        }
        T s = 0;
        for (index_t a = lo[0]; a < hi[0]; ++a)
          for (index_t b = lo[1]; b < hi[1]; ++b) {
            const T* row = xp + (a * g.in[1] + b) * g.in[2];
            for (index_t c = lo[2]; c < hi[2]; ++c) s += row[c];
          }
        yp[o] = s / static_cast<T>(divisor);
      });
    }
  });
}

/// dx [planes, in] (overwritten): each window spreads dy / divisor over its inputs.
template <class T>
void avg_pool_backward(const PoolGeometry& g, const AvgPoolMode& mode, const T* dy, T* dx) {
  const index_t ip = g.in_plane(), op = g.out_plane();
  parallel_for(0, g.planes, detail::pool_grain(op * g.kernel[0] * g.kernel[1] * g.kernel[2]), [&](index_t p0, index_t p1) {
    for (index_t p = p0; p < p1; ++p) {
      T* dxp = dx + p * ip;
      std::fill_n(dxp, ip, T(0));
      const T* dyp = dy + p * op;
      detail::for_each_avg_window(g, mode, [&](index_t o, const auto& lo, const auto& hi, index_t divisor) {
        if (divisor == 0) return;
        const T v = dyp[o] / static_cast<T>(divisor);
        for (index_t a = lo[0]; a < hi[0]; ++a)
          for (index_t b = lo[1]; b < hi[1]; ++b) {
            T* row = dxp + (a * g.in[1] + b) * g.in[2];
            for (index_t c = lo[2]; c < hi[2]; ++c) row[c] += v;
          }
      });
    }
  });
}

/// First input index of adaptive bin i of `bins` over `len`: floor(i * len / bins).
inline index_t adaptive_start(index_t i, index_t bins, index_t len) { return (i * len) / bins; }
/// One past the last input index of bin i: ceil((i + 1) * len / bins).
inline index_t adaptive_end(index_t i, index_t bins, index_t len) { return ((i + 1) * len + bins - 1) / bins; }

namespace detail {

/// Bin ranges per dimension, computed once per call (not per plane).
/// The bounds of every adaptive bin, computed once per call (not per plane). Kept inline for
/// up to kInline bins per dimension, so a pooling call allocates nothing; beyond that each
/// bound is computed when asked.
struct AdaptiveBins {
  static constexpr index_t kInline = 64;
  explicit AdaptiveBins(const PoolGeometry& g) : g_(g) {
    for (int d = 0; d < 3; ++d)
      for (index_t o = 0; o < std::min(g.out[d], kInline); ++o) {
        lo_[d][o] = adaptive_start(o, g.out[d], g.in[d]);
        hi_[d][o] = adaptive_end(o, g.out[d], g.in[d]);
      }
  }
  index_t lo(int d, index_t o) const { return o < kInline ? lo_[d][o] : adaptive_start(o, g_.out[d], g_.in[d]); }
  index_t hi(int d, index_t o) const { return o < kInline ? hi_[d][o] : adaptive_end(o, g_.out[d], g_.in[d]); }

 private:
  const PoolGeometry& g_;
  std::array<std::array<index_t, kInline>, 3> lo_{}, hi_{};
};

/// Calls f(o, lo, hi) for every adaptive bin of g (g.out are the bin counts).
template <class F>
void for_each_adaptive_bin(const PoolGeometry& g, const AdaptiveBins& bins, F&& f) {
  index_t o = 0;
  for (index_t a = 0; a < g.out[0]; ++a)
    for (index_t b = 0; b < g.out[1]; ++b)
      for (index_t c = 0; c < g.out[2]; ++c, ++o) {
        const std::array<index_t, 3> lo{bins.lo(0, a), bins.lo(1, b), bins.lo(2, c)};
        const std::array<index_t, 3> hi{bins.hi(0, a), bins.hi(1, b), bins.hi(2, c)};
        f(o, lo, hi);
      }
}

/// v / kd / kh / kw, divided in torch's order (a division by 1 is exact and skipped).
template <class T>
T divide_by_extent(T v, const std::array<index_t, 3>& lo, const std::array<index_t, 3>& hi) {
  for (int d = 0; d < 3; ++d)
    if (hi[d] - lo[d] != 1) v /= static_cast<T>(hi[d] - lo[d]);
  return v;
}

}  // namespace detail

/// y [planes, bins] = mean of x [planes, in] over each adaptive bin.
template <class T>
void adaptive_avg_pool_forward(const PoolGeometry& g, const T* x, T* y) {
  const index_t ip = g.in_plane(), op = g.out_plane();
  const detail::AdaptiveBins bins(g);
  parallel_for(0, g.planes, detail::pool_grain(ip + op), [&](index_t p0, index_t p1) {
    for (index_t p = p0; p < p1; ++p) {
      const T* xp = x + p * ip;
      T* yp = y + p * op;
      detail::for_each_adaptive_bin(g, bins, [&](index_t o, const auto& lo, const auto& hi) {
        T s = 0;
        for (index_t a = lo[0]; a < hi[0]; ++a)
          for (index_t b = lo[1]; b < hi[1]; ++b) {
            const T* row = xp + (a * g.in[1] + b) * g.in[2];
            for (index_t c = lo[2]; c < hi[2]; ++c) s += row[c];
          }
        yp[o] = detail::divide_by_extent(s, lo, hi);
      });
    }
  });
}

/// dx [planes, in] (overwritten): each bin spreads dy / (bin size) over its inputs.
template <class T>
void adaptive_avg_pool_backward(const PoolGeometry& g, const T* dy, T* dx) {
  const index_t ip = g.in_plane(), op = g.out_plane();
  const detail::AdaptiveBins bins(g);
  parallel_for(0, g.planes, detail::pool_grain(ip + op), [&](index_t p0, index_t p1) {
    for (index_t p = p0; p < p1; ++p) {
      T* dxp = dx + p * ip;
      std::fill_n(dxp, ip, T(0));
      const T* dyp = dy + p * op;
      detail::for_each_adaptive_bin(g, bins, [&](index_t o, const auto& lo, const auto& hi) {
        const T v = detail::divide_by_extent(dyp[o], lo, hi);
        for (index_t a = lo[0]; a < hi[0]; ++a)
          for (index_t b = lo[1]; b < hi[1]; ++b) {
            T* row = dxp + (a * g.in[1] + b) * g.in[2];
            for (index_t c = lo[2]; c < hi[2]; ++c) row[c] += v;
          }
      });
    }
  });
}

/// Source index of each of `out` nearest-neighbour outputs over `in` inputs:
/// min(floor(o * scale), in - 1) with a float scale, as torch 1.13's kernel for contiguous
/// (N, C, ...) inputs (measured: scale_factor 2.1 on 3 inputs reads 0,0,0,1,1,2; its
/// channels-last kernel, which C = 1 inputs also take, special-cases out == in and
/// out == 2 in instead). With a size the scale in / out makes those two cases exact anyway.
/// scale_factor <= 0 means "derive the scale from the sizes" (torch's scales = None).
inline std::vector<index_t> nearest_source_indices(index_t in, index_t out, double scale_factor) {
  std::vector<index_t> idx(static_cast<std::size_t>(out));
  const float scale = scale_factor > 0 ? static_cast<float>(1.0 / scale_factor)
                                       : static_cast<float>(in) / static_cast<float>(out);
  for (index_t o = 0; o < out; ++o)
    idx[o] = std::min(static_cast<index_t>(std::floor(static_cast<float>(o) * scale)), in - 1);
  return idx;
}

/// Nearest-neighbour maps per dimension (depth, height, width) for PoolGeometry g.
struct NearestMaps {
  std::array<std::vector<index_t>, 3> source;
};

/// y [planes, out] = x at the source indices.
template <class T>
void upsample_nearest_forward(const PoolGeometry& g, const NearestMaps& m, const T* x, T* y) {
  const index_t ip = g.in_plane(), op = g.out_plane();
  parallel_for(0, g.planes, detail::pool_grain(op), [&](index_t p0, index_t p1) {
    for (index_t p = p0; p < p1; ++p) {
      const T* xp = x + p * ip;
      T* yp = y + p * op;
      for (index_t a = 0; a < g.out[0]; ++a)
        for (index_t b = 0; b < g.out[1]; ++b) {
          const T* src = xp + (m.source[0][a] * g.in[1] + m.source[1][b]) * g.in[2];
          T* dst = yp + (a * g.out[1] + b) * g.out[2];
          for (index_t c = 0; c < g.out[2]; ++c) dst[c] = src[m.source[2][c]];
        }
    }
  });
}

/// dx [planes, in] (overwritten) = dy summed onto the source of each output.
template <class T>
void upsample_nearest_backward(const PoolGeometry& g, const NearestMaps& m, const T* dy, T* dx) {
  const index_t ip = g.in_plane(), op = g.out_plane();
  parallel_for(0, g.planes, detail::pool_grain(ip + op), [&](index_t p0, index_t p1) {
    for (index_t p = p0; p < p1; ++p) {
      T* dxp = dx + p * ip;
      std::fill_n(dxp, ip, T(0));
      const T* dyp = dy + p * op;
      for (index_t a = 0; a < g.out[0]; ++a)
        for (index_t b = 0; b < g.out[1]; ++b) {
          T* dst = dxp + (m.source[0][a] * g.in[1] + m.source[1][b]) * g.in[2];
          const T* src = dyp + (a * g.out[1] + b) * g.out[2];
          for (index_t c = 0; c < g.out[2]; ++c) dst[m.source[2][c]] += src[c];
        }
    }
  });
}

}  // namespace fec::kernels
