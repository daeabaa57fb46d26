// fec/ops/select.hpp: element-wise selection between tensors, with NumPy broadcasting:
// minimum, maximum and where. Gradient conventions are torch's: where sends the output
// gradient to the chosen side only; maximum/minimum send it to the larger/smaller input and
// split it half and half on ties (torch 1.13's rule, checked with python3-torch); a NaN in
// either input makes the output NaN and sends the gradient to both.
#pragma once

#include <cmath>
#include <vector>

#include "fec/kernels/elementwise.hpp"
#include "fec/ops/detail.hpp"

namespace fec {

namespace ops::detail {

/// The op behind maximum (Larger = true) and minimum.
template <bool Larger, std::floating_point T>
Var<T> extremum(const Var<T>& a, const Var<T>& b, const char* op, const char* call) {
  auto pick = [](T x, T y) {
    if (std::isnan(x) || std::isnan(y)) return x + y;  // NaN propagates
    return Larger ? (x < y ? y : x) : (y < x ? y : x);
  };
  return autograd::record(kernels::zip(a.value(), b.value(), pick, call), op, {&a, &b}, [call](autograd::Node<T>& n) {
    const Tensor<T>& av = n.input_value(0);
    const Tensor<T>& bv = n.input_value(1);
    // Share of the gradient that goes to the first input: 1 when it wins, 1/2 on a tie.
    auto share_first = [](T x, T y) {
      if (x == y) return T(0.5);
      return (Larger ? x < y : y < x) ? T(0) : T(1);
    };
    if (n.input_needs_grad(0)) {
      const Tensor<T> s = kernels::zip(av, bv, share_first, call);
      send(n, 0, kernels::zip(n.grad, s, [](T g, T k) { return g * k; }, call));
    }
    if (n.input_needs_grad(1)) {
      const Tensor<T> s = kernels::zip(bv, av, share_first, call);
      send(n, 1, kernels::zip(n.grad, s, [](T g, T k) { return g * k; }, call));
    }
  });
}

/// out = mask ? a : b on the output's shape; mask holds 1 (take a) or 0 (take b) there.
template <std::floating_point T>
Var<T> where_mask(Tensor<T> mask, const Var<T>& a, const Var<T>& b) {
  const Shape& shape = mask.shape();
  const Tensor<T> af = a.shape() == shape ? a.value() : kernels::broadcast_to(a.value(), shape);
  const Tensor<T> bf = b.shape() == shape ? b.value() : kernels::broadcast_to(b.value(), shape);
  Tensor<T> out = map3(mask, af, bf, [](T m, T x, T y) { return m != T(0) ? x : y; });
  return autograd::record(std::move(out), "where", {&a, &b}, [mask = std::move(mask)](autograd::Node<T>& n) {
    if (n.input_needs_grad(0))
      send(n, 0, kernels::zip(n.grad, mask, [](T g, T m) { return m != T(0) ? g : T(0); }, "where()"));
    if (n.input_needs_grad(1))
      send(n, 1, kernels::zip(n.grad, mask, [](T g, T m) { return m != T(0) ? T(0) : g; }, "where()"));
  });
}

}  // namespace ops::detail

/// Element-wise max of a and b, broadcast (torch.maximum).
template <std::floating_point T>
Var<T> maximum(const Var<T>& a, const Var<T>& b) {
  return ops::detail::extremum<true>(a, b, "maximum", "maximum()");
}

/// Element-wise min of a and b, broadcast (torch.minimum).
template <std::floating_point T>
Var<T> minimum(const Var<T>& a, const Var<T>& b) {
  return ops::detail::extremum<false>(a, b, "minimum", "minimum()");
}

/// torch.where(cond, a, b): a where cond is non-zero, b elsewhere; cond, a and b broadcast
/// together. cond is a constant (no gradient); a and b get the gradient where chosen.
template <std::floating_point T>
Var<T> where(const Tensor<T>& cond, const Var<T>& a, const Var<T>& b) {
  FEC_CHECK(cond.defined(), ValueError, "where(): the condition tensor is undefined");
  const Shape shape = broadcast_shapes(cond.shape(), broadcast_shapes(a.shape(), b.shape(), "where()"), "where()");
  Tensor<T> mask = kernels::map(cond, [](T c) { return c != T(0) ? T(1) : T(0); });  // NaN counts as true
  if (mask.shape() != shape) mask = kernels::broadcast_to(mask, shape);
  return ops::detail::where_mask(std::move(mask), a, b);
}

/// where() with a boolean mask, row-major over the broadcast shape of a and b.
template <std::floating_point T>
Var<T> where(const std::vector<bool>& cond, const Var<T>& a, const Var<T>& b) {
  const Shape shape = broadcast_shapes(a.shape(), b.shape(), "where()");
  FEC_CHECK(static_cast<index_t>(cond.size()) == fec::numel(shape), ShapeError, "where(): a mask of ",
            cond.size(), " values for the broadcast shape ", to_string(shape), " of ", to_string(a.shape()), " and ",
            to_string(b.shape()), " (", fec::numel(shape), " elements)");
  Tensor<T> mask = Tensor<T>::empty(shape);
  for (index_t i = 0; i < mask.numel(); ++i) mask[i] = cond[static_cast<std::size_t>(i)] ? T(1) : T(0);
  return ops::detail::where_mask(std::move(mask), a, b);
}

}  // namespace fec
