// fec/kernels/conv.hpp: convolution forward and backward on raw contiguous buffers, no
// autograd. Lowered to kernels::gemm through vol2col (kernels/im2col.hpp): per sample,
// group and block of output positions, Y_g = W_g * col_g (+ bias),
// dCol_g = W_g^T dY_g (then col2vol), dW_g += dY_g col_g^T.
// A 1x1(x1) convolution with stride 1 and no padding skips the column buffer: the sample
// itself is the [C_in, P] matrix. The same three kernels give the transposed convolution
// (its forward is this backward-data, see ops/conv.hpp).
//
// Threads: with at least two samples and two threads, samples run in parallel (one
// sample per worker at a time, serial GEMMs inside); otherwise they run one after another
// and kernels::gemm threads each GEMM over its fixed 64-row blocks. The weight gradient is
// the sum of per-sample gradients dW_n, each computed on its own and added to dW in sample
// order (dW = ((dW_0 + dW_1) + dW_2) ...), and each dW_n sums its column blocks in block
// order; the blocks depend on the shapes and conv_workspace_limit() only, so dW is bitwise
// the same for any thread count. Every other output element has one writer.
//
// Workspace: the backward pass lowers a sample in blocks of output positions so that each
// worker's column buffer plus its weight-gradient partial stays under
// conv_workspace_limit() bytes (default kDefaultConvWorkspaceBytes; see
// conv_backward_plan()), whatever the plane. The forward blocks whole output rows near kColumnBlockBytes for
// cache reuse.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "fec/core/parallel.hpp"
#include "fec/core/tensor.hpp"
#include "fec/kernels/gemm.hpp"
#include "fec/kernels/im2col.hpp"

namespace fec {

/// Default of conv_workspace_limit(): 32 MiB.
inline constexpr std::size_t kDefaultConvWorkspaceBytes = std::size_t{32} << 20;

namespace detail {
inline std::size_t& conv_workspace_limit_setting() {
  static std::size_t bytes = kDefaultConvWorkspaceBytes;
  return bytes;
}
}  // namespace detail

/// The most bytes of workspace one worker of a convolution backward pass (or of a
/// transposed-convolution forward) uses: its column block plus, for the weight gradient of
/// a batch, one weight-sized partial. A pass runs at most min(num_threads(), batch)
/// workers, so it holds at most that many times the limit. The floor is a column block of
/// kernels::kMinBlockColumns positions (or the whole plane, if smaller) plus the partial,
/// which a tiny limit cannot go below.
inline std::size_t conv_workspace_limit() { return detail::conv_workspace_limit_setting(); }

/// Sets conv_workspace_limit(); bytes >= 1. Not thread-safe: set it before running convs.
/// The column blocks depend on it (and on the shapes), never on the thread count, so
/// changing it may change the last bits of gradients but not their independence of it.
inline void set_conv_workspace_limit(std::size_t bytes) {
  FEC_CHECK(bytes >= 1, ValueError, "set_conv_workspace_limit(): bytes must be >= 1, got ", bytes);
  detail::conv_workspace_limit_setting() = bytes;
}

}  // namespace fec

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
/// bias may be null. With `weight_cache` (float, one group), the packed weights come from it,
/// keyed by `w_version` (the weight storage's version): packed once across calls, same bits.
template <std::floating_point T>
void conv_forward(const ConvGeometry& g, const T* x, const T* w, const T* bias, T* y,
                  const PackedLhsCache* weight_cache = nullptr, std::uint64_t w_version = 0) {
  const index_t P = g.out_plane(), K = g.group_k(), cog = g.out_channels / g.groups, OW = g.out[2];
  const index_t xs = g.in_channels * g.in_plane(), ys = g.out_channels * P;
  const index_t R = output_rows(g), rb = rows_per_block<T>(g);
  const bool direct = g.is_pointwise();
  // One group: the weights are op(A) of every product below (each column block of each
  // sample); packed once for all of them when there are several (one product packs them as
  // it goes, which keeps the packed copy in cache).
  std::optional<GemmLhs<T>> weights;
  std::shared_ptr<const PackedLhs> cached;
  if constexpr (std::is_same_v<T, float>)
    if (weight_cache && g.groups == 1) cached = weight_cache->get(false, cog, K, w, K, w_version);
  if (cached) {
    if constexpr (std::is_same_v<T, float>) weights.emplace(*cached);
  } else if (g.groups == 1 && g.batch * ((R + rb - 1) / rb) > 1) {
    weights.emplace(false, cog, K, w, K);
  }
  detail::for_each_batch_chunk(g.batch, detail::batch_chunks(g.batch), [&](index_t, index_t n0, index_t n1) {
    // The column block lives in this thread's scratch: reused across calls, no race for cached buffers.
    T* ws = direct ? nullptr
                   : fec::detail::thread_scratch<T>(fec::detail::ScratchSlot::conv_columns,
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
          vol2col(g, col, ws, r0 * OW, r1 * OW);
          col = ws;
          ldb = cols;
        }
        if (weights) {
          weights->product(false, cols, T(1), col, ldb, bias ? T(1) : T(0), yn + r0 * OW, P);
          continue;
        }
        for (index_t grp = 0; grp < g.groups; ++grp)
          gemm(false, false, cog, cols, K, T(1), w + grp * cog * K, K, col + grp * K * ldb, ldb, bias ? T(1) : T(0),
               yn + grp * cog * P + r0 * OW, P);
      }
    }
  });
}

/// How conv_backward() lowers a geometry: `block` output positions per column block
/// (the last one may be shorter), `workers` samples at a time, and the workspace that
/// takes (what conv_backward allocates besides its outputs). Blocks depend on the shapes
/// and the per-worker limit only, never on the thread count, so the weight gradient's
/// summation order does not either.
struct ConvBackwardPlan {
  index_t block = 1;            ///< output positions per column block
  index_t workers = 1;          ///< samples processed at the same time
  std::size_t column_bytes = 0; ///< one worker's column buffer
  std::size_t partial_bytes = 0;///< one worker's weight-gradient partial (0 without dW)
  std::size_t workspace_bytes() const { return static_cast<std::size_t>(workers) * (column_bytes + partial_bytes); }
};

template <std::floating_point T>
ConvBackwardPlan conv_backward_plan(const ConvGeometry& g, bool with_dw, std::size_t limit = conv_workspace_limit()) {
  ConvBackwardPlan plan;
  const index_t P = std::max<index_t>(g.out_plane(), 1);
  const std::size_t col_rows = static_cast<std::size_t>(g.in_channels * g.kernel_volume());
  plan.partial_bytes = with_dw && g.batch > 1 ? static_cast<std::size_t>(g.out_channels * g.group_k()) * sizeof(T) : 0;
  if (g.is_pointwise()) {
    plan.block = P;  // the sample is its own column matrix: no buffer
  } else {
    const std::size_t per_column = col_rows * sizeof(T);
    const std::size_t budget = limit > plan.partial_bytes ? limit - plan.partial_bytes : 0;
    // At least kMinBlockColumns positions: one-column GEMMs would cost far more than the
    // memory saved (measured 3x on a 256-channel 3x3 layer with a 512 KiB limit).
    plan.block = std::clamp<index_t>(static_cast<index_t>(budget / per_column), std::min(kMinBlockColumns, P), P);
    plan.column_bytes = static_cast<std::size_t>(plan.block) * per_column;
  }
  const index_t workers = std::min<index_t>(num_threads(), g.batch);
  plan.workers = in_parallel_region() || workers < 2 ? 1 : workers;
  return plan;
}

/// Gradients of conv_forward from dy [N, C_out, OD, OH, OW]: dx (overwritten) and dw
/// (overwritten); either may be null. x is read only for dw.
template <std::floating_point T>
void conv_backward(const ConvGeometry& g, const T* x, const T* w, const T* dy, T* dx, T* dw) {
  if (!dx && !dw) return;
  const index_t P = g.out_plane(), K = g.group_k(), cog = g.out_channels / g.groups;
  const index_t xs = g.in_channels * g.in_plane(), ys = g.out_channels * P, wsize = g.out_channels * K;
  const bool direct = g.is_pointwise();
  const ConvBackwardPlan plan = conv_backward_plan<T>(g, dw != nullptr);
  const index_t block = plan.block, workers = plan.workers, col_rows = g.in_channels * g.kernel_volume();
  // dw_n (sample n's weight gradient) goes to dwn: dw itself for sample 0, else a partial.
  auto sample = [&](index_t n, T* ws, T* dwn) {
    const T* dyn = dy + n * ys;
    if (dx && !direct) std::fill_n(dx + n * xs, xs, T(0));
    for (index_t p0 = 0; p0 < P; p0 += block) {
      const index_t cols = std::min(P, p0 + block) - p0;
      if (dx) {  // dCol_g = W_g^T dY_g, then scattered back onto the input
        T* dcol = direct ? dx + n * xs + p0 : ws;  // direct: dx is the [C_in, P] matrix
        const index_t ldc = direct ? P : cols;
        for (index_t grp = 0; grp < g.groups; ++grp)
          gemm(true, false, K, cols, cog, T(1), w + grp * cog * K, K, dyn + grp * cog * P + p0, P, T(0),
               dcol + grp * K * ldc, ldc);
        if (!direct) col2vol_add(g, dcol, dx + n * xs, p0, p0 + cols);
      }
      if (dwn) {  // dW_n,g (+)= dY_g col_g^T, column blocks summed in order
        const T* col = x + n * xs + p0;  // direct: the sample is the [C_in, P] matrix
        index_t ldb = P;
        if (!direct) {
          vol2col(g, x + n * xs, ws, p0, p0 + cols);
          col = ws;
          ldb = cols;
        }
        for (index_t grp = 0; grp < g.groups; ++grp)
          gemm(false, true, cog, K, cols, T(1), dyn + grp * cog * P + p0, P, col + grp * K * ldb, ldb,
               p0 == 0 ? T(0) : T(1), dwn + grp * cog * K, K);
      }
    }
  };
  // Waves of samples run in parallel, each sample's weight gradient in a partial of its own,
  // then the partials are added to dw in sample order: dw = ((dw_0 + dw_1) + dw_2) + ...
  // whatever the wave size, so the bits do not depend on the thread count. A wave holds as
  // many samples as the workspace limit allows partials for (at least one per worker), so a
  // batch of small samples enters few parallel regions. One worker: one sample at a time,
  // outside a parallel region, so the GEMMs and column transforms thread inside it.
  const index_t col_elems = direct ? 0 : col_rows * block;
  const bool partials = dw && g.batch > 1;
  const std::size_t partial_bytes = sizeof(T) * static_cast<std::size_t>(std::max<index_t>(wsize, 1));
  const index_t wave = workers < 2 ? 1
                                   : std::clamp<index_t>(static_cast<index_t>(conv_workspace_limit() / partial_bytes),
                                                         workers, g.batch);
  std::vector<Tensor<T>> ws(static_cast<std::size_t>(workers)), partial(partials ? static_cast<std::size_t>(wave) : 0);
  if (!direct)
    for (auto& t : ws) t = Tensor<T>::empty({col_elems});
  for (auto& t : partial) t = Tensor<T>::empty({wsize});
  for (index_t n0 = 0; n0 < g.batch; n0 += wave) {
    const index_t n1 = std::min(g.batch, n0 + wave);
    parallel_for(n0, n1, 1, [&](index_t lo, index_t hi) {
      T* wsp = direct ? nullptr : ws[workers < 2 ? 0 : static_cast<std::size_t>(thread_index())].data();
      for (index_t n = lo; n < hi; ++n)
        sample(n, wsp, dw ? (n == 0 ? dw : partial[static_cast<std::size_t>(n - n0)].data()) : nullptr);
    });
    if (!partials) continue;
    parallel_for(0, wsize, 4096, [&](index_t i0, index_t i1) {
      for (index_t n = std::max<index_t>(n0, 1); n < n1; ++n) {
        const T* p = partial[static_cast<std::size_t>(n - n0)].data();
        for (index_t i = i0; i < i1; ++i) dw[i] += p[i];
      }
    });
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
