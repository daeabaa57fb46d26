// fec/kernels/gemm.hpp: C = alpha * op(A) op(B) + beta * C on row-major buffers, through
// Eigen (or the BLAS behind it with EIGEN_USE_BLAS). The only place fec multiplies
// matrices; every matmul, linear and convolution lowers to it.
//
// Threads: fec, not Eigen, parallelises GEMM. Large products are cut into fixed blocks of
// kGemmRowBlock rows of C — the cut depends on the shapes only, never on the thread count —
// and each block is one single-threaded Eigen product, run on parallel_for's threads. Every
// element of C is therefore summed in the same order with 1 thread or 16: results are
// bitwise independent of the thread count. (Eigen's own threaded GEMM picks its depth
// blocking from the thread count, so its last bits change with it.)
#pragma once

#include <Eigen/Core>

#include "fec/core/parallel.hpp"
#include "fec/core/shape.hpp"

namespace fec::kernels {

/// Rows of C per parallel GEMM block.
inline constexpr index_t kGemmRowBlock = 64;

namespace detail {

/// Eigen stays single-threaded: fec's parallel_for owns the threads (set once).
inline void keep_eigen_single_threaded() {
  static const bool once = [] {
    Eigen::setNbThreads(1);
    return true;
  }();
  (void)once;
}

template <class T>
void gemm_block(bool trans_a, bool trans_b, index_t m, index_t n, index_t k, T alpha, const T* a, index_t lda,
                const T* b, index_t ldb, T beta, T* c, index_t ldc) {
  using Mat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using CMap = Eigen::Map<const Mat, Eigen::Unaligned, Eigen::OuterStride<>>;
  using MMap = Eigen::Map<Mat, Eigen::Unaligned, Eigen::OuterStride<>>;
  MMap cm(c, m, n, Eigen::OuterStride<>(ldc));
  if (k == 0) {
    if (beta == T(0)) cm.setZero();
    else cm *= beta;
    return;
  }
  // Stored shapes: A is (M x K), or (K x M) when transposed; likewise B.
  CMap am(a, trans_a ? k : m, trans_a ? m : k, Eigen::OuterStride<>(lda));
  CMap bm(b, trans_b ? n : k, trans_b ? k : n, Eigen::OuterStride<>(ldb));
  auto product = [&](const auto& lhs, const auto& rhs) {
    if (beta == T(0)) {
      if (alpha == T(1)) cm.noalias() = lhs * rhs;
      else cm.noalias() = alpha * (lhs * rhs);
    } else {
      if (beta != T(1)) cm *= beta;
      cm.noalias() += alpha * (lhs * rhs);
    }
  };
  if (!trans_a && !trans_b) product(am, bm);
  else if (trans_a && !trans_b) product(am.transpose(), bm);
  else if (!trans_a && trans_b) product(am, bm.transpose());
  else product(am.transpose(), bm.transpose());
}

}  // namespace detail

/// Row-major GEMM with leading dimensions; op(X) is X or X^T as trans_x says.
/// op(A) is M x K, op(B) is K x N, C is M x N with leading dimension ldc.
template <class T>
void gemm(bool trans_a, bool trans_b, index_t m, index_t n, index_t k, T alpha, const T* a, index_t lda, const T* b,
          index_t ldb, T beta, T* c, index_t ldc) {
  if (m == 0 || n == 0) return;
  detail::keep_eigen_single_threaded();
  // Split only products worth it; the decision and the cut depend on the shapes alone.
  const bool split = m >= 2 * kGemmRowBlock && double(m) * double(n) * double(k) >= double(1 << 20);
  if (!split) {
    detail::gemm_block(trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    return;
  }
  const index_t blocks = (m + kGemmRowBlock - 1) / kGemmRowBlock;
  parallel_for(0, blocks, 1, [&](index_t lo, index_t hi) {
    for (index_t blk = lo; blk < hi; ++blk) {
      const index_t r0 = blk * kGemmRowBlock, rows = std::min(kGemmRowBlock, m - r0);
      // Rows r0.. of op(A): rows of A, or columns of the stored A when transposed.
      const T* a_blk = trans_a ? a + r0 : a + r0 * lda;
      detail::gemm_block(trans_a, trans_b, rows, n, k, alpha, a_blk, lda, b, ldb, beta, c + r0 * ldc, ldc);
    }
  });
}

}  // namespace fec::kernels
