// fec/ops/reduce.hpp: sum, mean, var and max over all elements or chosen dimensions
// (keepdim as in PyTorch; var uses Bessel's correction by default, torch.var's rule), and
// logsumexp along one dimension (shifted by the maximum, torch's stable form).
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "fec/kernels/reduce.hpp"
#include "fec/ops/detail.hpp"
#include "fec/ops/shape.hpp"

namespace fec {

namespace ops::detail {

/// Normalised, sorted, duplicate-free dims; empty `dims` means all of them.
inline std::vector<index_t> reduction_dims(const Shape& shape, std::vector<index_t> dims, const char* call) {
  const index_t rank = static_cast<index_t>(shape.size());
  if (dims.empty()) {
    for (index_t d = 0; d < rank; ++d) dims.push_back(d);
    return dims;
  }
  for (auto& d : dims) d = normalize_dim(d, rank, call);
  std::sort(dims.begin(), dims.end());
  FEC_CHECK(std::adjacent_find(dims.begin(), dims.end()) == dims.end(), ShapeError, call,
            ": a dimension appears twice in the reduction of shape ", to_string(shape));
  return dims;
}

/// Shape after reducing `dims` (sorted), with or without the kept size-1 dims.
inline Shape reduce_shape(const Shape& shape, const std::vector<index_t>& dims, bool keepdim) {
  Shape out;
  for (index_t d = 0; d < static_cast<index_t>(shape.size()); ++d) {
    const bool reduced = std::binary_search(dims.begin(), dims.end(), d);
    if (!reduced) out.push_back(shape[d]);
    else if (keepdim) out.push_back(1);
  }
  return out;
}

/// Sum over sorted `dims`, result with the reduced dims kept as size 1.
template <std::floating_point T>
Tensor<T> sum_keepdim(const Tensor<T>& x, const std::vector<index_t>& dims) {
  Tensor<T> r = x;
  for (auto it = dims.rbegin(); it != dims.rend(); ++it) r = kernels::sum_dim(r, *it, true);
  if (dims.empty()) r = r.clone();
  return r;
}

}  // namespace ops::detail

/// Sum over `dims` (all when empty).
template <std::floating_point T>
Var<T> sum(const Var<T>& x, const std::vector<index_t>& dims = {}, bool keepdim = false) {
  const auto d = ops::detail::reduction_dims(x.shape(), dims, "sum()");
  Tensor<T> r = ops::detail::sum_keepdim(x.value(), d).reshape(ops::detail::reduce_shape(x.shape(), d, keepdim));
  return autograd::record(std::move(r), "sum", {&x}, [d](autograd::Node<T>& n) {
    const Shape& in = n.input_shape(0);
    ops::detail::send(n, 0, kernels::broadcast_to(n.grad.reshape(ops::detail::reduce_shape(in, d, true)), in));
  });
}

/// Mean over `dims` (all when empty).
template <std::floating_point T>
Var<T> mean(const Var<T>& x, const std::vector<index_t>& dims = {}, bool keepdim = false) {
  const auto d = ops::detail::reduction_dims(x.shape(), dims, "mean()");
  index_t count = 1;
  for (index_t k : d) count *= x.shape()[k];
  const T scale = count > 0 ? T(1) / T(count) : std::numeric_limits<T>::quiet_NaN();
  Tensor<T> r = ops::detail::sum_keepdim(x.value(), d);
  for (auto& v : r.span()) v *= scale;
  r = r.reshape(ops::detail::reduce_shape(x.shape(), d, keepdim));
  return autograd::record(std::move(r), "mean", {&x}, [d, scale](autograd::Node<T>& n) {
    const Shape& in = n.input_shape(0);
    Tensor<T> g = kernels::map(n.grad, [scale](T v) { return v * scale; });
    ops::detail::send(n, 0, kernels::broadcast_to(g.reshape(ops::detail::reduce_shape(in, d, true)), in));
  });
}

/// Variance over `dims` with `correction` (1 = unbiased, torch.var's default; 0 = population).
template <std::floating_point T>
Var<T> var(const Var<T>& x, const std::vector<index_t>& dims = {}, index_t correction = 1, bool keepdim = false) {
  const auto d = ops::detail::reduction_dims(x.shape(), dims, "var()");
  index_t count = 1;
  for (index_t k : d) count *= x.shape()[k];
  const T denom = T(std::max<index_t>(count - correction, 0));
  Tensor<T> m = ops::detail::sum_keepdim(x.value(), d);
  for (auto& v : m.span()) v /= T(count);
  Tensor<T> centered = kernels::zip(x.value(), m, std::minus<T>{}, "var()");
  Tensor<T> r = ops::detail::sum_keepdim(kernels::map(centered, [](T c) { return c * c; }), d);
  for (auto& v : r.span()) v /= denom;
  r = r.reshape(ops::detail::reduce_shape(x.shape(), d, keepdim));
  return autograd::record(std::move(r), "var", {&x}, [d, denom, centered](autograd::Node<T>& n) {
    const Shape& in = n.input_shape(0);
    const Tensor<T> g = n.grad.reshape(ops::detail::reduce_shape(in, d, true));
    ops::detail::send(n, 0, kernels::zip(centered, g, [denom](T c, T gv) { return T(2) * c * gv / denom; },
                                         "var()"));
  });
}

/// Max along `dim`; the gradient goes to the first maximal element (PyTorch's choice).
template <std::floating_point T>
Var<T> max(const Var<T>& x, index_t dim, bool keepdim = false) {
  const index_t dn = normalize_dim(dim, x.dim(), "max()");
  auto [values, arg] = kernels::max_dim(x.value(), dn, keepdim);
  return autograd::record(std::move(values), "max", {&x}, [dn, arg = std::move(arg)](autograd::Node<T>& n) {
    const Shape& in = n.input_shape(0);
    const auto v = kernels::reduce_view(in, dn);
    Tensor<T> g = Tensor<T>::zeros(in);
    for (index_t o = 0; o < v.outer; ++o)
      for (index_t i = 0; i < v.inner; ++i)
        g[(o * v.n + arg[o * v.inner + i]) * v.inner + i] = n.grad[o * v.inner + i];
    ops::detail::send(n, 0, std::move(g));
  });
}

/// Max of all elements (a scalar).
template <std::floating_point T>
Var<T> max(const Var<T>& x) {
  FEC_CHECK(x.numel() > 0, ShapeError, "max(): empty tensor of shape ", to_string(x.shape()));
  return max(reshape(x, {x.numel()}), 0, false);
}

/// log(sum(exp(x))) along `dim`, computed as m + log(sum(exp(x - m))) with m the maximum
/// (taken as 0 when it is infinite, as torch does, so all -inf gives -inf and +inf gives
/// +inf; an empty dimension gives -inf). The gradient is g * exp(x - out), i.e. softmax.
template <std::floating_point T>
Var<T> logsumexp(const Var<T>& x, index_t dim, bool keepdim = false) {
  const index_t dn = normalize_dim(dim, x.dim(), "logsumexp()");
  const auto v = kernels::reduce_view(x.shape(), dn);
  Tensor<T> out = Tensor<T>::empty(kernels::reduced_shape(x.shape(), dn, keepdim));
  const T* px = x.value().data();
  T* po = out.data();
  parallel_for(0, v.outer, std::max<index_t>(1, 16384 / std::max<index_t>(v.n * v.inner, 1)),
               [&](index_t lo, index_t hi) {
    for (index_t o = lo; o < hi; ++o)
      for (index_t i = 0; i < v.inner; ++i) {
        if (v.n == 0) {  // an empty dimension; x's data may be null, so no pointer into it
          po[o * v.inner + i] = -std::numeric_limits<T>::infinity();
          continue;
        }
        const T* src = px + o * v.n * v.inner + i;
        T m = -std::numeric_limits<T>::infinity();
        bool nan = false;
        for (index_t r = 0; r < v.n; ++r) {
          const T val = src[r * v.inner];
          nan = nan || std::isnan(val);
          m = val > m ? val : m;
        }
        if (std::isinf(m)) m = T(0);
        double s = 0;
        for (index_t r = 0; r < v.n; ++r) s += std::exp(static_cast<double>(src[r * v.inner] - m));
        po[o * v.inner + i] = nan ? std::numeric_limits<T>::quiet_NaN() : static_cast<T>(std::log(s)) + m;
      }
  });
  return autograd::record(std::move(out), "logsumexp", {&x}, [dn](autograd::Node<T>& n) {
    const Tensor<T>& xv = n.input_value(0);
    const Tensor<T>& y = n.output_value();
    const auto rv = kernels::reduce_view(xv.shape(), dn);
    Tensor<T> g = Tensor<T>::empty(xv.shape());
    const T* px = xv.data();
    const T* py = y.data();
    const T* pg = n.grad.data();
    T* pd = g.data();
    parallel_for(0, rv.outer, std::max<index_t>(1, 16384 / std::max<index_t>(rv.n * rv.inner, 1)),
                 [&](index_t lo, index_t hi) {
      for (index_t o = lo; o < hi; ++o)
        for (index_t r = 0; r < rv.n; ++r)
          for (index_t i = 0; i < rv.inner; ++i) {
            const index_t k = (o * rv.n + r) * rv.inner + i, j = o * rv.inner + i;
            pd[k] = pg[j] * std::exp(px[k] - py[j]);
          }
    });
    ops::detail::send(n, 0, std::move(g));
  });
}

/// Indices of the first maximum along `dim`.
template <std::floating_point T>
std::vector<index_t> argmax(const Tensor<T>& x, index_t dim) {
  return kernels::max_dim(x, normalize_dim(dim, x.dim(), "argmax()"), false).second;
}

}  // namespace fec
