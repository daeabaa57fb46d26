// fec/kernels/gemm.hpp: C = alpha * op(A) op(B) + beta * C on row-major buffers, through
// Eigen (or the BLAS behind it with EIGEN_USE_BLAS). The only place fec multiplies
// matrices; every matmul, linear and convolution lowers to it.
#pragma once

#include <Eigen/Core>

#include "fec/core/shape.hpp"

namespace fec::kernels {

/// Row-major GEMM with leading dimensions; op(X) is X or X^T as trans_x says.
/// A is M x K after op, B is K x N after op, C is M x N with leading dimension ldc.
template <class T>
void gemm(bool trans_a, bool trans_b, index_t m, index_t n, index_t k, T alpha, const T* a,
          index_t lda, const T* b, index_t ldb, T beta, T* c, index_t ldc) {
  using Mat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using CMap = Eigen::Map<const Mat, Eigen::Unaligned, Eigen::OuterStride<>>;
  using MMap = Eigen::Map<Mat, Eigen::Unaligned, Eigen::OuterStride<>>;
  MMap cm(c, m, n, Eigen::OuterStride<>(ldc));
  if (m == 0 || n == 0) return;
  if (k == 0) {
    if (beta == T(0)) cm.setZero();
    else cm *= beta;
    return;
  }
  // Stored shapes: A is (M x K) or (K x M) when transposed; likewise B.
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

}  // namespace fec::kernels
