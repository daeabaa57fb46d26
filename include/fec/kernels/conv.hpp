// fec/kernels/conv.hpp: convolution forward and backward on raw contiguous buffers, no
// autograd. Lowered to kernels::gemm through vol2col (kernels/im2col.hpp): per sample,
// group and cache-sized block of output rows, Y_g = W_g * col_g (+ bias),
// dCol_g = W_g^T dY_g (then col2vol), dW_g += dY_g col_g^T.
// A 1x1(x1) convolution with stride 1 and no padding skips the column buffer: the sample
// itself is the [C_in, P] matrix. The same three kernels give the transposed convolution
// (its forward is this backward-data, see ops/conv.hpp).
//
// Threads: with at least one sample per thread the batch is split into one contiguous
// chunk per thread and each GEMM runs serially inside it; with fewer samples they run one
// after another and Eigen threads each GEMM. Weight gradients of chunks are summed in
// chunk order, so a result depends only on the inputs and the thread count.
#pragma once

#include <algorithm>
#include <vector>

#include "fec/core/parallel.hpp"
#include "fec/core/tensor.hpp"
#include "fec/kernels/gemm.hpp"
#include "fec/kernels/im2col.hpp"

namespace fec::kernels {

namespace detail {

/// Chunks the batch is split into: one per thread when every thread gets a sample, else 1.
inline index_t batch_chunks(index_t batch) {
  const index_t threads = num_threads();
  return (threads > 1 && batch >= threads && !in_parallel_region()) ? threads : 1;
}

/// body(chunk, n0, n1) for the chunks of [0, batch), in parallel.
template <class Body>
void for_each_batch_chunk(index_t batch, index_t chunks, Body&& body) {
  parallel_for(0, chunks, 1, [&](index_t c0, index_t c1) {
    for (index_t c = c0; c < c1; ++c) body(c, batch * c / chunks, batch * (c + 1) / chunks);
  });
}

}  // namespace detail

/// Output rows (od, oh) per column block: the block [C_in * kvol, rows * OW] of T is kept
/// near kColumnBlockBytes so that it is still in cache when the GEMM reads it, but at
/// least kMinBlockColumns wide (thinner GEMMs lose more than the cache saves); a 1x1
/// convolution without stride or padding needs no column buffer and uses one block.
inline constexpr double kColumnBlockBytes = 512.0 * 1024;
inline constexpr index_t kMinBlockColumns = 256;

template <std::floating_point T>
index_t rows_per_block(const ConvGeometry& g) {
  const index_t rows = std::max<index_t>(output_rows(g), 1), ow = std::max<index_t>(g.out[2], 1);
  if (g.is_pointwise()) return rows;
  const double row_bytes = static_cast<double>(g.in_channels * g.kernel_volume() * ow) * sizeof(T);
  const index_t by_cache = static_cast<index_t>(kColumnBlockBytes / row_bytes);
  const index_t by_width = (kMinBlockColumns + ow - 1) / ow;
  return std::clamp<index_t>(std::max(by_cache, by_width), 1, rows);
}

/// y [N, C_out, OD, OH, OW] = conv(x [N, C_in, D, H, W], w [C_out, C_in/groups, kd, kh, kw]) + bias.
/// bias may be null.
template <std::floating_point T>
void conv_forward(const ConvGeometry& g, const T* x, const T* w, const T* bias, T* y) {
  const index_t P = g.out_plane(), K = g.group_k(), cog = g.out_channels / g.groups, OW = g.out[2];
  const index_t xs = g.in_channels * g.in_plane(), ys = g.out_channels * P;
  const index_t R = output_rows(g), rb = rows_per_block<T>(g);
  const bool direct = g.is_pointwise();
  detail::for_each_batch_chunk(g.batch, detail::batch_chunks(g.batch), [&](index_t, index_t n0, index_t n1) {
    // The column block lives in this thread's scratch: reused across calls, no race for cached buffers.
    T* ws = direct ? nullptr
                   : fec::detail::thread_scratch<T>(fec::detail::ScratchSlot::ConvColumns,
                                                    static_cast<std::size_t>(g.in_channels * g.kernel_volume() * rb * OW));
    for (index_t n = n0; n < n1; ++n) {
      T* yn = y + n * ys;
      if (bias)
        for (index_t co = 0; co < g.out_channels; ++co) std::fill_n(yn + co * P, P, bias[co]);
      for (index_t r0 = 0; r0 < R; r0 += rb) {
        const index_t r1 = std::min(R, r0 + rb), cols = (r1 - r0) * OW;
        const T* col = x + n * xs;  // direct: the sample is the [C_in, P] matrix
        index_t ldb = P;
        if (!direct) {
          vol2col(g, col, ws, r0, r1);
          col = ws;
          ldb = cols;
        }
        for (index_t grp = 0; grp < g.groups; ++grp)
          gemm(false, false, cog, cols, K, T(1), w + grp * cog * K, K, col + grp * K * ldb, ldb, bias ? T(1) : T(0),
               yn + grp * cog * P + r0 * OW, P);
      }
    }
  });
}

/// Gradients of conv_forward from dy [N, C_out, OD, OH, OW]: dx (overwritten) and dw
/// (overwritten); either may be null. x is read only for dw.
template <std::floating_point T>
void conv_backward(const ConvGeometry& g, const T* x, const T* w, const T* dy, T* dx, T* dw) {
  if (!dx && !dw) return;
  const index_t P = g.out_plane(), K = g.group_k(), cog = g.out_channels / g.groups, OW = g.out[2];
  const index_t xs = g.in_channels * g.in_plane(), ys = g.out_channels * P, wsize = g.out_channels * K;
  // One block per sample here: blocking the backward GEMMs was measured slower (ResNet
  // stem 7x7/2, N = 8: 200 ms blocked vs 55 ms, one thread), unlike the forward.
  const index_t R = output_rows(g), rb = std::max<index_t>(R, 1);
  const bool direct = g.is_pointwise();
  index_t chunks = detail::batch_chunks(g.batch);
  // Every chunk but the first sums its weight gradient into a buffer of its own; keep
  // that memory bounded (large-weight layers have small planes and thread well in GEMM).
  if (dw && chunks > 1 && static_cast<double>(chunks - 1) * wsize * sizeof(T) > 256.0 * (1 << 20)) chunks = 1;
  std::vector<Tensor<T>> partial(dw ? static_cast<std::size_t>(chunks) : 0);
  detail::for_each_batch_chunk(g.batch, chunks, [&](index_t chunk, index_t n0, index_t n1) {
    Tensor<T> ws = direct ? Tensor<T>() : Tensor<T>::empty({g.in_channels * g.kernel_volume() * rb * OW});
    T* dwc = nullptr;
    if (dw) {
      if (chunk == 0) {
        dwc = dw;
      } else {
        partial[chunk] = Tensor<T>::empty({wsize});
        dwc = partial[chunk].data();
      }
      std::fill_n(dwc, wsize, T(0));
    }
    for (index_t n = n0; n < n1; ++n) {
      const T* dyn = dy + n * ys;
      if (dx && !direct) std::fill_n(dx + n * xs, xs, T(0));
      for (index_t r0 = 0; r0 < R; r0 += rb) {
        const index_t r1 = std::min(R, r0 + rb), cols = (r1 - r0) * OW;
        if (dx) {  // dCol_g = W_g^T dY_g, then scattered back onto the input
          T* dcol = direct ? dx + n * xs : ws.data();
          const index_t ldc = direct ? P : cols;
          for (index_t grp = 0; grp < g.groups; ++grp)
            gemm(true, false, K, cols, cog, T(1), w + grp * cog * K, K, dyn + grp * cog * P + r0 * OW, P, T(0),
                 dcol + grp * K * ldc, ldc);
          if (!direct) col2vol_add(g, dcol, dx + n * xs, r0, r1);
        }
        if (dw) {  // dW_g += dY_g col_g^T
          const T* col = x + n * xs;
          index_t ldb = P;
          if (!direct) {
            vol2col(g, col, ws.data(), r0, r1);
            col = ws.data();
            ldb = cols;
          }
          for (index_t grp = 0; grp < g.groups; ++grp)
            gemm(false, true, cog, K, cols, T(1), dyn + grp * cog * P + r0 * OW, P, col + grp * K * ldb, ldb, T(1),
                 dwc + grp * cog * K, K);
        }
      }
    }
  });
  for (index_t c = 1; c < static_cast<index_t>(partial.size()); ++c) {
    const T* p = partial[c].data();
    for (index_t i = 0; i < wsize; ++i) dw[i] += p[i];
  }
}

/// db[c] = sum over samples and positions of dy [N, C, plane] (bias gradient).
template <std::floating_point T>
void channel_sum(index_t batch, index_t channels, index_t plane, const T* dy, T* db) {
  parallel_for(0, channels, std::max<index_t>(1, 32768 / std::max<index_t>(batch * plane, 1)), [&](index_t c0, index_t c1) {
    for (index_t c = c0; c < c1; ++c) {
      T s = 0;
      for (index_t n = 0; n < batch; ++n) {
        const T* p = dy + (n * channels + c) * plane;
        for (index_t i = 0; i < plane; ++i) s += p[i];
      }
      db[c] = s;
    }
  });
}

/// y[n, c, :] += bias[c] for y [N, C, plane].
template <std::floating_point T>
void add_channel_bias(index_t batch, index_t channels, index_t plane, const T* bias, T* y) {
  parallel_for(0, batch * channels, std::max<index_t>(1, 32768 / std::max<index_t>(plane, 1)), [&](index_t r0, index_t r1) {
    for (index_t r = r0; r < r1; ++r) {
      const T b = bias[r % channels];
      T* p = y + r * plane;
      for (index_t i = 0; i < plane; ++i) p[i] += b;
    }
  });
}

}  // namespace fec::kernels
