// fec/ops/detail.hpp: small helpers shared by the op families (not public API).
#pragma once

#include "fec/autograd/var.hpp"
#include "fec/kernels/elementwise.hpp"

namespace fec::ops::detail {

/// Sends `g` to input i of `n`, summed down to that input's shape (undoing broadcasting).
template <std::floating_point T>
void send(autograd::Node<T>& n, std::size_t i, Tensor<T> g) {
  if (!n.input_needs_grad(i)) return;
  autograd::Node<T>& in = n.input(i);
  if (g.shape() != in.value.shape()) g = kernels::sum_to(g, in.value.shape());
  autograd::accumulate(in, std::move(g));
}

/// out[k] = f(a[k], b[k], c[k]) for three tensors of one shape.
template <std::floating_point T, class F>
Tensor<T> map3(const Tensor<T>& a, const Tensor<T>& b, const Tensor<T>& c, F f) {
  Tensor<T> out = Tensor<T>::empty(a.shape());
  const T *pa = a.data(), *pb = b.data(), *pc = c.data();
  T* po = out.data();
  parallel_for(0, a.numel(), 32768, [&](index_t lo, index_t hi) {
    for (index_t i = lo; i < hi; ++i) po[i] = f(pa[i], pb[i], pc[i]);
  });
  return out;
}

}  // namespace fec::ops::detail
