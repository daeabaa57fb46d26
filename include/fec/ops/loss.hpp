// fec/ops/loss.hpp: the losses with torch.nn.functional's definitions and defaults:
// mse_loss, smooth_l1_loss (beta), binary_cross_entropy_with_logits (pos_weight, stable
// log-sigmoid form) and gaussian_nll_loss (variance clamped at eps without blocking its
// gradient, as torch does). Reduction: mean (default), sum or none.
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>

#include "fec/ops/arithmetic.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/reduce.hpp"

namespace fec {

enum class Reduction { none, mean, sum };

namespace ops::detail {

template <std::floating_point T>
Var<T> reduce_loss(const Var<T>& loss, Reduction r) {
  switch (r) {
    case Reduction::mean: return mean(loss);
    case Reduction::sum: return sum(loss);
    case Reduction::none: break;
  }
  return loss;
}

template <std::floating_point T>
void check_same_shape(const Var<T>& input, const Var<T>& target, const char* call) {
  FEC_CHECK(input.shape() == target.shape(), ShapeError, call, ": input ", to_string(input.shape()),
            " and target ", to_string(target.shape()), " differ");
}

}  // namespace ops::detail

/// mean((input - target)^2)
template <std::floating_point T>
Var<T> mse_loss(const Var<T>& input, const Var<T>& target, Reduction reduction = Reduction::mean) {
  ops::detail::check_same_shape(input, target, "mse_loss()");
  return ops::detail::reduce_loss(square(input - target), reduction);
}

/// 0.5 d^2 / beta where |d| < beta, else |d| - 0.5 beta (d = input - target).
template <std::floating_point T>
Var<T> smooth_l1_loss(const Var<T>& input, const Var<T>& target, Reduction reduction = Reduction::mean,
                      std::type_identity_t<T> beta = T(1)) {
  ops::detail::check_same_shape(input, target, "smooth_l1_loss()");
  FEC_CHECK(beta >= 0, ValueError, "smooth_l1_loss(): beta must be >= 0, got ", beta);
  const T b = beta;
  const Var<T> d = input - target;
  Var<T> l = ops::detail::pointwise(
      d, "smooth_l1",
      [b](T x) { return std::abs(x) < b ? T(0.5) * x * x / b : std::abs(x) - T(0.5) * b; },
      [b](T x, T) { return std::abs(x) < b ? x / b : (x > 0 ? T(1) : (x < 0 ? T(-1) : T(0))); });
  return ops::detail::reduce_loss(l, reduction);
}

/// -[p y log s(x) + (1 - y) log(1 - s(x))], written as (1-y) x + (1 + (p-1) y) softplus(-x)
/// so large logits do not overflow. pos_weight (optional) broadcasts against the input.
template <std::floating_point T>
Var<T> binary_cross_entropy_with_logits(const Var<T>& input, const Var<T>& target,
                                        Reduction reduction = Reduction::mean,
                                        const Var<T>* pos_weight = nullptr) {
  ops::detail::check_same_shape(input, target, "binary_cross_entropy_with_logits()");
  const Var<T> sp = softplus(-input);
  Var<T> l;
  if (pos_weight) {
    l = (T(1) - target) * input + (T(1) + (*pos_weight - T(1)) * target) * sp;
  } else {
    l = (T(1) - target) * input + sp;
  }
  return ops::detail::reduce_loss(l, reduction);
}

/// 0.5 (log(max(var, eps)) + (input - target)^2 / max(var, eps)) [+ 0.5 log(2 pi) if full].
/// var has the input's shape, or a shared variance per row: input's shape with the last
/// size 1, or without the last dimension (torch unsqueezes that one), or any shape that
/// broadcasts to the input's.
template <std::floating_point T>
Var<T> gaussian_nll_loss(const Var<T>& input, const Var<T>& target, const Var<T>& var_in, bool full = false,
                         std::type_identity_t<T> eps = T(1e-6), Reduction reduction = Reduction::mean) {
  ops::detail::check_same_shape(input, target, "gaussian_nll_loss()");
  // torch's homoscedastic case var [..., N] for input [..., N, D] is checked before any
  // broadcast: without it var [N] would broadcast along D (wrong when N == D, an error otherwise).
  const bool row_var = input.dim() >= 1 && var_in.dim() == input.dim() - 1 &&
                       std::equal(var_in.shape().begin(), var_in.shape().end(), input.shape().begin());
  const Var<T> var = row_var ? unsqueeze(var_in, -1) : var_in;
  FEC_CHECK(var.shape() == input.shape() || (var.dim() == input.dim() && var.shape().back() == 1) ||
                broadcast_shapes(var.shape(), input.shape(), "gaussian_nll_loss()") == input.shape(),
            ShapeError, "gaussian_nll_loss(): var ", to_string(var.shape()), " does not fit input ",
            to_string(input.shape()));
  for (T v : var.value().span())
    FEC_CHECK(v >= 0, ValueError, "gaussian_nll_loss(): var has a negative entry (", v, ")");
  // Clamp without cutting the gradient (torch clamps a clone under no_grad).
  const T e = eps;
  const Var<T> v = ops::detail::pointwise(var, "clamp_min_straight_through",
                                          [e](T x) { return std::max(x, e); }, [](T, T) { return T(1); });
  Var<T> l = T(0.5) * (log(v) + square(input - target) / v);
  if (full) l = l + T(0.5 * std::log(2.0 * std::numbers::pi));
  return ops::detail::reduce_loss(l, reduction);
}

}  // namespace fec
