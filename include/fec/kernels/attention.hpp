// fec/kernels/attention.hpp: scaled dot-product attention on raw contiguous buffers, no
// autograd: out = softmax(q k^T * scale + mask) v per slice (a batch/head index), with
// q [L, E], k [S, E], v [S, Ev], an optional additive mask broadcast to [L, S] and a causal
// cut (query i sees keys j <= i, torch's tril of ones(L, S)). A row whose keys are all
// masked gives zeros.
//
// Two ways to compute the same thing (equal up to rounding):
//  - row-blocked (attention_forward / attention_backward with probs == nullptr): slices are
//    processed in blocks of query rows whose scores [rows, S] live in a per-worker buffer;
//    the forward keeps only each row's log-sum-exp lse [L], and the backward recomputes the
//    block's probabilities P = exp(q k^T * scale + mask - lse) (the recompute of
//    FlashAttention, Dao et al. 2022, without its online softmax: a block holds whole rows).
//    Memory: O(L) saved per slice plus O(rows * S) of workspace per worker.
//  - materialised (probs != nullptr): the [L, S] probabilities of every slice are written
//    to `probs` and read back in backward (what MultiheadAttention's weights need).
// Under causal masking the blocked path skips keys past the block's last query.
//
// Threads: forward work items are (slice, row block), each output row computed by one
// worker. Backward items are (slice, group of row blocks): dq rows have one writer; dk and
// dv sum each group's blocks in block order and the groups in group order (per-group
// partials added after each wave of items). Blocks and groups depend on the shapes only,
// so results are bitwise independent of the thread count.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

#include <Eigen/Core>

#include "fec/core/parallel.hpp"
#include "fec/core/shape.hpp"
#include "fec/core/tensor.hpp"
#include "fec/kernels/gemm.hpp"

namespace fec::kernels {

/// Extents of one attention call: `slices` independent (batch, head) problems.
struct AttentionGeometry {
  index_t slices = 1;
  index_t l = 1;   ///< queries
  index_t s = 1;   ///< keys
  index_t e = 1;   ///< query/key features
  index_t ev = 1;  ///< value features
  double scale = 1;
  bool causal = false;
};

/// An additive mask broadcast to the scores [slices..., L, S]: element (b, i, j) is
/// data[offset(b) + i * row_stride + j * col_stride], where offset walks the batch dims
/// with their broadcast strides (0 where the mask has size 1).
template <class T>
struct AttentionMaskView {
  const T* data = nullptr;
  Shape batch;          ///< the scores' batch dims
  Shape batch_strides;  ///< the mask's strides for them (broadcast: 0)
  index_t row_stride = 0;
  index_t col_stride = 0;

  index_t offset(index_t b) const {
    index_t off = 0;
    for (index_t d = static_cast<index_t>(batch.size()) - 1; d >= 0; --d) {
      off += (b % batch[d]) * batch_strides[d];
      b /= batch[d];
    }
    return off;
  }
};

/// Bytes one row block of scores may take: rows_per_attention_block() keeps [rows, S] near
/// this so that the block stays in cache between its GEMMs and its softmax.
inline constexpr std::size_t kAttentionBlockBytes = std::size_t{256} * 1024;
/// Fewest query rows per block (thinner GEMMs lose more than the cache saves).
inline constexpr index_t kMinAttentionBlockRows = 32;

/// AttentionPath::automatic materialises the probabilities while one slice's take at most
/// kAttentionMaterializeSliceBytes (L * S * sizeof(T)) and the whole call's at most
/// kAttentionMaterializeBytes, and row-blocks beyond. Measured on one core (process CPU
/// time, float, E = 64, forward + backward): materialised is faster while a slice fits the
/// cache (64 x 64 x 32 slices: 1.1 vs 1.6 ms; L = S = 512 x 4: 25 vs 30 ms; 1024 x 8:
/// 229 vs 291 ms: the backward's recompute dominates), row-blocked beyond (L = S = 2048:
/// 126 vs 186 ms; 4096: 580 vs 710 ms, causal 274 vs 667 ms). The call-wide cap bounds
/// memory where many small slices would add up (a video U-Net's spatial attention).
inline constexpr std::size_t kAttentionMaterializeSliceBytes = std::size_t{4} << 20;
inline constexpr std::size_t kAttentionMaterializeBytes = std::size_t{64} << 20;

/// Query rows per block of the row-blocked path: a function of the shapes only.
template <class T>
index_t rows_per_attention_block(const AttentionGeometry& g) {
  const std::size_t row_bytes = static_cast<std::size_t>(std::max<index_t>(g.s, 1)) * sizeof(T);
  const index_t by_cache = static_cast<index_t>(kAttentionBlockBytes / row_bytes);
  return std::clamp<index_t>(by_cache, std::min<index_t>(kMinAttentionBlockRows, std::max<index_t>(g.l, 1)),
                             std::max<index_t>(g.l, 1));
}

/// Query rows per work item of the row-blocked backward: whole row blocks, at least
/// kAttentionGroupRows, so that one long slice still splits across threads. Each item
/// but a slice's first sums its key/value gradients into a partial [S, E + Ev].
inline constexpr index_t kAttentionGroupRows = 256;

template <class T>
index_t attention_group_rows(const AttentionGeometry& g) {
  const index_t rb = rows_per_attention_block<T>(g);
  return rb * ((kAttentionGroupRows + rb - 1) / rb);
}

/// Workspace the row-blocked path allocates per worker (forward: one block of scores;
/// backward: two, P and dP, plus the [S, E + Ev] partials when a slice has several
/// groups), in elements of the score blocks.
template <class T>
index_t attention_block_elements(const AttentionGeometry& g) {
  return rows_per_attention_block<T>(g) * g.s;
}

namespace detail {

/// Keys query row i (0-based in the slice) may see: min(S, i + 1) when causal, else S.
inline index_t attention_row_end(const AttentionGeometry& g, index_t i) {
  return g.causal ? std::min(g.s, i + 1) : g.s;
}

/// Adds the mask to rows [i0, i0 + rows) of one slice's scores (leading dimension ld, the
/// first `cols` keys stored) and cuts them causally; returns nothing, keys past a row's
/// end are left for the caller (they are never read).
template <class T>
void add_mask_rows(T* p, index_t rows, index_t cols, index_t ld, index_t i0, const T* mask, index_t mrs,
                   index_t mcs, const AttentionGeometry& g) {
  if (!mask) return;
  for (index_t r = 0; r < rows; ++r) {
    T* row = p + r * ld;
    const index_t end = std::min(cols, attention_row_end(g, i0 + r));
    const T* mrow = mask + (i0 + r) * mrs;
    if (mcs == 1)
      Eigen::Map<Eigen::Array<T, Eigen::Dynamic, 1>>(row, end) += Eigen::Map<const Eigen::Array<T, Eigen::Dynamic, 1>>(mrow, end);
    else
      for (index_t j = 0; j < end; ++j) row[j] += mrow[j * mcs];
  }
}

/// Masked scores -> probabilities in place (row softmax over each row's live keys, zeros
/// past them and for rows with every key masked); lse[r] (when given) gets the row's
/// log-sum-exp, -inf for a fully masked row.
template <class T>
void softmax_rows(T* p, index_t rows, index_t cols, index_t ld, index_t i0, const AttentionGeometry& g, T* lse) {
  constexpr T neg_inf = -std::numeric_limits<T>::infinity();
  for (index_t r = 0; r < rows; ++r) {
    T* row = p + r * ld;
    const index_t end = std::min(cols, attention_row_end(g, i0 + r));
    T m = neg_inf;
    for (index_t j = 0; j < end; ++j) m = std::max(m, row[j]);
    if (m == neg_inf) {  // every key masked: the row attends to nothing
      std::fill_n(row, cols, T(0));
      if (lse) lse[r] = neg_inf;
      continue;
    }
    auto live = Eigen::Map<Eigen::Array<T, Eigen::Dynamic, 1>>(row, end);
    live = (live - m).exp();  // Eigen's vectorised exp: the softmax's hot loop
    const T sum = live.sum();
    live *= T(1) / sum;
    std::fill(row + end, row + cols, T(0));
    if (lse) lse[r] = m + std::log(sum);
  }
}

/// Masked scores -> P = exp(score - lse) in place (the forward's probabilities, recomputed).
template <class T>
void probabilities_from_lse(T* p, index_t rows, index_t cols, index_t ld, index_t i0, const AttentionGeometry& g,
                            const T* lse) {
  constexpr T neg_inf = -std::numeric_limits<T>::infinity();
  for (index_t r = 0; r < rows; ++r) {
    T* row = p + r * ld;
    const index_t end = std::min(cols, attention_row_end(g, i0 + r));
    if (lse[r] == neg_inf) {
      std::fill_n(row, cols, T(0));
      continue;
    }
    auto live = Eigen::Map<Eigen::Array<T, Eigen::Dynamic, 1>>(row, end);
    live = (live - lse[r]).exp();
    std::fill(row + end, row + cols, T(0));
  }
}

/// dP -> dS = P * (dP - rowsum(P * dP)) in place (the softmax backward), row by row.
template <class T>
void softmax_backward_rows(T* dp, const T* p, index_t rows, index_t cols, index_t ld) {
  for (index_t r = 0; r < rows; ++r) {
    auto row = Eigen::Map<Eigen::Array<T, Eigen::Dynamic, 1>>(dp + r * ld, cols);
    const auto prow = Eigen::Map<const Eigen::Array<T, Eigen::Dynamic, 1>>(p + r * ld, cols);
    const T dot = (row * prow).sum();
    row = prow * (row - dot);
  }
}

}  // namespace detail

/// out [slices, L, Ev] = attention(q [slices, L, E], k [slices, S, E], v [slices, S, Ev]).
/// Row-blocked when probs is null (lse [slices, L] then required: the backward's only
/// saved activation); materialised when probs [slices, L, S] is given (lse may be null).
template <class T>
void attention_forward(const AttentionGeometry& g, const T* q, const T* k, const T* v,
                       const AttentionMaskView<T>& mask, T* out, T* lse, T* probs) {
  const index_t L = g.l, S = g.s, E = g.e, Ev = g.ev;
  const T scale = static_cast<T>(g.scale);
  if (probs) {
    parallel_for(0, g.slices, 1, [&](index_t lo, index_t hi) {
      for (index_t b = lo; b < hi; ++b) {
        T* pb = probs + b * L * S;
        gemm(false, true, L, S, E, scale, q + b * L * E, E, k + b * S * E, E, T(0), pb, S);
        const T* mb = mask.data ? mask.data + mask.offset(b) : nullptr;
        detail::add_mask_rows(pb, L, S, S, 0, mb, mask.row_stride, mask.col_stride, g);
        detail::softmax_rows(pb, L, S, S, 0, g, lse ? lse + b * L : static_cast<T*>(nullptr));
        gemm(false, false, L, Ev, S, T(1), pb, S, v + b * S * Ev, Ev, T(0), out + b * L * Ev, Ev);
      }
    });
    return;
  }
  const index_t rb = rows_per_attention_block<T>(g), blocks = (L + rb - 1) / rb;
  parallel_for(0, g.slices * blocks, 1, [&](index_t lo, index_t hi) {
    Tensor<T> ws = Tensor<T>::empty({rb * S});
    for (index_t item = lo; item < hi; ++item) {
      const index_t b = item / blocks, i0 = (item % blocks) * rb, rows = std::min(rb, L - i0);
      const index_t cols = g.causal ? std::min(S, i0 + rows) : S;  // keys any row of the block sees
      T* p = ws.data();
      gemm(false, true, rows, cols, E, scale, q + (b * L + i0) * E, E, k + b * S * E, E, T(0), p, cols);
      const T* mb = mask.data ? mask.data + mask.offset(b) : nullptr;
      detail::add_mask_rows(p, rows, cols, cols, i0, mb, mask.row_stride, mask.col_stride, g);
      detail::softmax_rows(p, rows, cols, cols, i0, g, lse + b * L + i0);
      gemm(false, false, rows, Ev, cols, T(1), p, cols, v + b * S * Ev, Ev, T(0), out + (b * L + i0) * Ev, Ev);
    }
  });
}

/// Gradients of attention_forward from dout [slices, L, Ev]: dq, dk, dv (each overwritten,
/// or null when not wanted). Row-blocked (recomputing from lse) when probs is null, else
/// from the saved probabilities.
template <class T>
void attention_backward(const AttentionGeometry& g, const T* q, const T* k, const T* v,
                        const AttentionMaskView<T>& mask, const T* lse, const T* probs, const T* dout, T* dq, T* dk,
                        T* dv) {
  const index_t L = g.l, S = g.s, E = g.e, Ev = g.ev;
  const T scale = static_cast<T>(g.scale);
  if (!dq && !dk && !dv) return;
  if (probs) {
    parallel_for(0, g.slices, 1, [&](index_t lo, index_t hi) {
      Tensor<T> ds = dq || dk ? Tensor<T>::empty({L * S}) : Tensor<T>();
      for (index_t b = lo; b < hi; ++b) {
        const T* P = probs + b * L * S;
        const T* G = dout + b * L * Ev;
        if (dv) gemm(true, false, S, Ev, L, T(1), P, S, G, Ev, T(0), dv + b * S * Ev, Ev);
        if (!dq && !dk) continue;
        // dP = G V^T, then dS = P * (dP - rowsum(dP * P)) (the softmax backward).
        gemm(false, true, L, S, Ev, T(1), G, Ev, v + b * S * Ev, Ev, T(0), ds.data(), S);
        detail::softmax_backward_rows(ds.data(), P, L, S, S);
        if (dq) gemm(false, false, L, E, S, scale, ds.data(), S, k + b * S * E, E, T(0), dq + b * L * E, E);
        if (dk) gemm(true, false, S, E, L, scale, ds.data(), S, q + b * L * E, E, T(0), dk + b * S * E, E);
      }
    });
    return;
  }
  // Work items are (slice, group of query rows). An item's dq rows are its own; its dk and
  // dv contributions (summed over its row blocks in order) go straight into dk/dv for a
  // slice's first group, else into a partial that is added after the item's wave, in item
  // order. Groups depend on the shapes only, so the sums do not depend on the threads.
  const index_t rb = rows_per_attention_block<T>(g), group = attention_group_rows<T>(g);
  const index_t groups = (L + group - 1) / group, items = g.slices * groups;
  index_t workers = std::min<index_t>(num_threads(), items);
  if (workers < 2 || in_parallel_region()) workers = 1;
  const bool partials = groups > 1 && (dk || dv);
  std::vector<Tensor<T>> pw(static_cast<std::size_t>(workers)), dpw(pw.size()), pk(pw.size()), pv(pw.size());
  for (std::size_t w = 0; w < pw.size(); ++w) {
    pw[w] = Tensor<T>::empty({rb * S});
    if (dq || dk) dpw[w] = Tensor<T>::empty({rb * S});
    if (partials && dk) pk[w] = Tensor<T>::empty({S * E});
    if (partials && dv) pv[w] = Tensor<T>::empty({S * Ev});
  }
  auto item = [&](index_t t, std::size_t slot) {
    const index_t b = t / groups, r0 = (t % groups) * group, r1 = std::min(L, r0 + group);
    const T* qb = q + b * L * E;
    const T* kb = k + b * S * E;
    const T* vb = v + b * S * Ev;
    const T* mb = mask.data ? mask.data + mask.offset(b) : nullptr;
    T* dkb = !dk ? nullptr : r0 == 0 ? dk + b * S * E : pk[slot].data();
    T* dvb = !dv ? nullptr : r0 == 0 ? dv + b * S * Ev : pv[slot].data();
    if (dkb) std::fill_n(dkb, S * E, T(0));
    if (dvb) std::fill_n(dvb, S * Ev, T(0));
    for (index_t i0 = r0; i0 < r1; i0 += rb) {
      const index_t rows = std::min(rb, r1 - i0), cols = g.causal ? std::min(S, i0 + rows) : S;
      const T* G = dout + (b * L + i0) * Ev;
      T* p = pw[slot].data();
      gemm(false, true, rows, cols, E, scale, qb + i0 * E, E, kb, E, T(0), p, cols);
      detail::add_mask_rows(p, rows, cols, cols, i0, mb, mask.row_stride, mask.col_stride, g);
      detail::probabilities_from_lse(p, rows, cols, cols, i0, g, lse + b * L + i0);
      if (dvb) gemm(true, false, cols, Ev, rows, T(1), p, cols, G, Ev, T(1), dvb, Ev);
      if (!dq && !dk) continue;
      T* ds = dpw[slot].data();
      gemm(false, true, rows, cols, Ev, T(1), G, Ev, vb, Ev, T(0), ds, cols);
      detail::softmax_backward_rows(ds, p, rows, cols, cols);
      if (dq) gemm(false, false, rows, E, cols, scale, ds, cols, kb, E, T(0), dq + (b * L + i0) * E, E);
      if (dkb) gemm(true, false, cols, E, rows, scale, ds, cols, qb + i0 * E, E, T(1), dkb, E);
    }
  };
  for (index_t t0 = 0; t0 < items; t0 += workers) {
    const index_t t1 = std::min(items, t0 + workers);
    parallel_for(t0, t1, 1, [&](index_t lo, index_t hi) {
      for (index_t t = lo; t < hi; ++t) item(t, static_cast<std::size_t>(t - t0));
    });
    if (!partials) continue;
    for (index_t t = t0; t < t1; ++t) {  // partials of later groups, in item order
      if (t % groups == 0) continue;
      const index_t b = t / groups;
      const std::size_t slot = static_cast<std::size_t>(t - t0);
      auto add = [](T* dst, const T* src, index_t n) {
        parallel_for(0, n, 16384, [&](index_t i0, index_t i1) {
          for (index_t i = i0; i < i1; ++i) dst[i] += src[i];
        });
      };
      if (dk) add(dk + b * S * E, pk[slot].data(), S * E);
      if (dv) add(dv + b * S * Ev, pv[slot].data(), S * Ev);
    }
  }
}

}  // namespace fec::kernels
