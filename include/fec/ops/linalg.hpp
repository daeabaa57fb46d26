// fec/ops/linalg.hpp: matmul with torch.matmul's rules (1-D promotion, broadcast batch
// dimensions) and linear (y = x W^T + b, W stored [out, in] as in torch.nn.Linear).
// Both lower to kernels::gemm; backward: dA = dC B^T, dB = A^T dC, summed over any
// broadcast batch dimensions.
#pragma once

#include <optional>

#include "fec/kernels/gemm.hpp"
#include "fec/ops/detail.hpp"
#include "fec/ops/shape.hpp"

namespace fec {

namespace ops::detail {

/// C[b] = op(A[b]) op(B[b]) over broadcast batch dims; A and B have rank >= 2.
/// Returns C with shape batch + [M, N].
template <std::floating_point T>
Tensor<T> batched_matmul(const Tensor<T>& a, bool ta, const Tensor<T>& b, bool tb, const char* call) {
  const index_t ra = a.dim(), rb = b.dim();
  const index_t m = ta ? a.shape()[ra - 1] : a.shape()[ra - 2];
  const index_t ka = ta ? a.shape()[ra - 2] : a.shape()[ra - 1];
  const index_t kb = tb ? b.shape()[rb - 1] : b.shape()[rb - 2];
  const index_t n = tb ? b.shape()[rb - 2] : b.shape()[rb - 1];
  FEC_CHECK(ka == kb, ShapeError, call, ": inner dimensions differ: ", to_string(a.shape()), " x ",
            to_string(b.shape()));
  const Shape ba(a.shape().begin(), a.shape().end() - 2), bb(b.shape().begin(), b.shape().end() - 2);
  const Shape batch = broadcast_shapes(ba, bb, call);
  Shape out_shape = batch;
  out_shape.push_back(m);
  out_shape.push_back(n);
  Tensor<T> c = Tensor<T>::empty(out_shape);
  const index_t lda = a.shape()[ra - 1], ldb = b.shape()[rb - 1];
  // A batched over a 2-D B without transposition is one big GEMM: fold batch into M.
  if (bb.empty() && !ta) {
    kernels::gemm(false, tb, numel(batch) * m, n, ka, T(1), a.data(), lda, b.data(), ldb, T(0), c.data(), n);
    return c;
  }
  const Shape sa = broadcast_strides(ba, batch), sb = broadcast_strides(bb, batch);
  const index_t nb = numel(batch), mat_a = a.shape()[ra - 2] * lda, mat_b = b.shape()[rb - 2] * ldb;
  parallel_for(0, nb, 1, [&](index_t lo, index_t hi) {
    for (index_t i = lo; i < hi; ++i) {
      index_t rem = i, oa = 0, ob = 0;
      for (index_t d = static_cast<index_t>(batch.size()) - 1; d >= 0; --d) {
        const index_t k = rem % batch[d];
        rem /= batch[d];
        oa += k * sa[d];
        ob += k * sb[d];
      }
      kernels::gemm(ta, tb, m, n, ka, T(1), a.data() + oa * mat_a, lda, b.data() + ob * mat_b, ldb, T(0),
                    c.data() + i * m * n, n);
    }
  });
  return c;
}

}  // namespace ops::detail

/// torch.matmul: 1-D x 1-D is a dot product, 1-D operands are promoted (and the added
/// dimension removed), batch dimensions broadcast.
template <std::floating_point T>
Var<T> matmul(const Var<T>& a, const Var<T>& b) {
  FEC_CHECK(a.dim() >= 1 && b.dim() >= 1, ShapeError, "matmul(): both operands need rank >= 1, got ",
            to_string(a.shape()), " x ", to_string(b.shape()));
  if (a.dim() == 1 || b.dim() == 1) {
    const Var<T> a2 = a.dim() == 1 ? unsqueeze(a, 0) : a;
    const Var<T> b2 = b.dim() == 1 ? unsqueeze(b, -1) : b;
    Var<T> c = matmul(a2, b2);
    if (b.dim() == 1) c = squeeze(c, -1);
    if (a.dim() == 1) c = squeeze(c, a.dim() == 1 && b.dim() == 1 ? -1 : -2);
    return c;
  }
  Tensor<T> c = ops::detail::batched_matmul(a.value(), false, b.value(), false, "matmul()");
  return autograd::record(std::move(c), "matmul", {&a, &b}, [](autograd::Node<T>& n) {
    const Tensor<T>& av = n.input_value(0);
    const Tensor<T>& bv = n.input_value(1);
    if (n.input_needs_grad(0))
      ops::detail::send(n, 0, ops::detail::batched_matmul(n.grad, false, bv, true, "matmul() backward"));
    if (n.input_needs_grad(1)) {
      if (bv.dim() == 2 && av.dim() > 2) {  // fold batch: dB = A_flat^T dC_flat
        const index_t k = av.shape().back(), nn = bv.shape()[1];
        Tensor<T> gb = Tensor<T>::empty(bv.shape());
        kernels::gemm(true, false, k, nn, av.numel() / k, T(1), av.data(), k, n.grad.data(), nn, T(0),
                      gb.data(), nn);
        ops::detail::send(n, 1, std::move(gb));
      } else {
        ops::detail::send(n, 1, ops::detail::batched_matmul(av, true, n.grad, false, "matmul() backward"));
      }
    }
  });
}

/// y = x W^T + b over the last dimension of x: x [..., in], W [out, in], b [out] or none.
template <std::floating_point T>
Var<T> linear(const Var<T>& x, const Var<T>& weight, const Var<T>* bias = nullptr) {
  FEC_CHECK(weight.dim() == 2, ShapeError, "linear(): weight must be [out, in], got ", to_string(weight.shape()));
  FEC_CHECK(x.dim() >= 1 && x.shape().back() == weight.shape()[1], ShapeError,
            "linear(): input features differ from the weight's: input ", to_string(x.shape()), ", weight ",
            to_string(weight.shape()));
  const index_t in = weight.shape()[1], out = weight.shape()[0], rows = x.numel() / std::max<index_t>(in, 1);
  if (bias)
    FEC_CHECK(bias->dim() == 1 && bias->shape()[0] == out, ShapeError, "linear(): bias must be [", out,
              "], got ", to_string(bias->shape()));
  Shape shape = x.shape();
  shape.back() = out;
  Tensor<T> y = Tensor<T>::empty(shape);
  if (bias) {  // y = broadcast bias, then y += x W^T in one GEMM (beta = 1)
    const T* pb = bias->value().data();
    for (index_t r = 0; r < rows; ++r) std::copy_n(pb, out, y.data() + r * out);
  }
  kernels::gemm(false, true, rows, out, in, T(1), x.value().data(), in, weight.value().data(), in,
                bias ? T(1) : T(0), y.data(), out);
  auto rule = [rows, in, out](autograd::Node<T>& n) {
    const T* g = n.grad.data();
    if (n.input_needs_grad(0)) {  // dx = dy W
      Tensor<T> gx = Tensor<T>::empty(n.input_shape(0));
      kernels::gemm(false, false, rows, in, out, T(1), g, out, n.input_value(1).data(), in, T(0), gx.data(), in);
      ops::detail::send(n, 0, std::move(gx));
    }
    if (n.input_needs_grad(1)) {  // dW = dy^T x
      Tensor<T> gw = Tensor<T>::empty({out, in});
      kernels::gemm(true, false, out, in, rows, T(1), g, out, n.input_value(0).data(), in, T(0), gw.data(), in);
      ops::detail::send(n, 1, std::move(gw));
    }
    if (n.num_inputs() > 2 && n.input_needs_grad(2)) {  // db = sum over rows of dy
      Tensor<T> gb = Tensor<T>::zeros({out});
      for (index_t r = 0; r < rows; ++r)
        for (index_t j = 0; j < out; ++j) gb[j] += g[r * out + j];
      ops::detail::send(n, 2, std::move(gb));
    }
  };
  if (bias) return autograd::record(std::move(y), "linear", {&x, &weight, bias}, rule);
  return autograd::record(std::move(y), "linear", {&x, &weight}, rule);
}

template <std::floating_point T>
Var<T> linear(const Var<T>& x, const Var<T>& weight, const Var<T>& bias) {
  return linear(x, weight, &bias);
}

}  // namespace fec
