// fec/ops/shape.hpp: differentiable layout ops: reshape (a view), flatten, squeeze and
// unsqueeze, permute and transpose, slice (Python slicing rules, with step), select,
// index_select, concat and stack (from a vector or a braced list), chunk and split (into a
// vector of pieces, each a slice), repeat (torch.Tensor.repeat) and broadcast_to.
#pragma once

#include <initializer_list>
#include <span>

#include <numeric>
#include <vector>

#include "fec/kernels/layout.hpp"
#include "fec/ops/detail.hpp"

namespace fec {

/// A view with a new shape (one size may be -1); the gradient is reshaped back.
template <std::floating_point T>
Var<T> reshape(const Var<T>& x, Shape shape) {
  return autograd::record(x.value().reshape(shape), "reshape", {&x}, [](autograd::Node<T>& n) {
    ops::detail::send(n, 0, n.grad.reshape(n.input_shape(0)));
  });
}

/// Merges dims start..end (inclusive, negative counts from the end) into one.
template <std::floating_point T>
Var<T> flatten(const Var<T>& x, index_t start = 0, index_t end = -1) {
  if (x.dim() == 0) return reshape(x, {1});
  const index_t s = normalize_dim(start, x.dim(), "flatten()"), e = normalize_dim(end, x.dim(), "flatten()");
  FEC_CHECK(s <= e, ShapeError, "flatten(): start dim ", start, " after end dim ", end);
  Shape shape(x.shape().begin(), x.shape().begin() + s);
  index_t m = 1;
  for (index_t d = s; d <= e; ++d) m *= x.shape()[d];
  shape.push_back(m);
  shape.insert(shape.end(), x.shape().begin() + e + 1, x.shape().end());
  return reshape(x, shape);
}

/// Inserts a size-1 dimension at `dim` (in [-rank-1, rank]).
template <std::floating_point T>
Var<T> unsqueeze(const Var<T>& x, index_t dim) {
  const index_t d = normalize_dim(dim, x.dim() + 1, "unsqueeze()");
  Shape shape = x.shape();
  shape.insert(shape.begin() + d, 1);
  return reshape(x, shape);
}

/// Removes dimension `dim`, which must have size 1.
template <std::floating_point T>
Var<T> squeeze(const Var<T>& x, index_t dim) {
  const index_t d = normalize_dim(dim, x.dim(), "squeeze()");
  FEC_CHECK(x.shape()[d] == 1, ShapeError, "squeeze(): dimension ", dim, " of shape ", to_string(x.shape()),
            " has size ", x.shape()[d], ", not 1");
  Shape shape = x.shape();
  shape.erase(shape.begin() + d);
  return reshape(x, shape);
}

/// Reorders dimensions: out.shape[d] = x.shape[perm[d]].
template <std::floating_point T>
Var<T> permute(const Var<T>& x, Shape perm) {
  const index_t rank = x.dim();
  FEC_CHECK(static_cast<index_t>(perm.size()) == rank, ShapeError, "permute(): ", perm.size(),
            " dims given for a tensor of shape ", to_string(x.shape()));
  unsigned used = 0;  // one bit per dimension (rank <= Shape::kMaxRank)
  for (auto& p : perm) {
    p = normalize_dim(p, rank, "permute()");
    FEC_CHECK(!(used >> p & 1u), ShapeError, "permute(): dimension ", p, " appears twice");
    used |= 1u << p;
  }
  return autograd::record(kernels::permute(x.value(), perm), "permute", {&x}, [perm](autograd::Node<T>& n) {
    ops::detail::send(n, 0, kernels::permute(n.grad, kernels::inverse_permutation(perm)));
  });
}

/// Swaps two dimensions.
template <std::floating_point T>
Var<T> transpose(const Var<T>& x, index_t d0, index_t d1) {
  Shape perm(static_cast<std::size_t>(x.dim()));
  std::iota(perm.begin(), perm.end(), index_t{0});
  std::swap(perm[normalize_dim(d0, x.dim(), "transpose()")], perm[normalize_dim(d1, x.dim(), "transpose()")]);
  return permute(x, perm);
}

/// x[..., start:end:step, ...] along `dim`, with Python's rules: negative start/end count
/// from the end, out-of-range bounds are clipped; step must be positive.
template <std::floating_point T>
Var<T> slice(const Var<T>& x, index_t dim, index_t start, index_t end, index_t step = 1) {
  const index_t d = normalize_dim(dim, x.dim(), "slice()");
  FEC_CHECK(step > 0, ValueError, "slice(): step must be positive, got ", step);
  const index_t n = x.shape()[d];
  auto clip = [n](index_t v) { return std::clamp<index_t>(v < 0 ? v + n : v, 0, n); };
  const index_t s = clip(start), e = std::max(clip(end), s);
  return autograd::record(kernels::slice(x.value(), d, s, e, step), "slice", {&x},
                          [d, s, step](autograd::Node<T>& n) {
                            Tensor<T> g = Tensor<T>::zeros(n.input_shape(0));
                            kernels::slice_scatter_add(g, n.grad, d, s, step);
                            ops::detail::send(n, 0, std::move(g));
                          });
}

/// Element `index` along `dim` (the dimension is removed); negative index from the end.
template <std::floating_point T>
Var<T> select(const Var<T>& x, index_t dim, index_t index) {
  const index_t d = normalize_dim(dim, x.dim(), "select()");
  const index_t n = x.shape()[d];
  FEC_CHECK(index >= -n && index < n, ShapeError, "select(): index ", index, " out of range for dimension ",
            dim, " of shape ", to_string(x.shape()));
  const index_t i = index < 0 ? index + n : index;
  return squeeze(slice(x, d, i, i + 1), d);
}

/// Rows `indices` along `dim` (repeats allowed; their gradients add up).
template <std::floating_point T>
Var<T> index_select(const Var<T>& x, index_t dim, std::vector<index_t> indices) {
  const index_t d = normalize_dim(dim, x.dim(), "index_select()");
  for (index_t& i : indices) {
    FEC_CHECK(i >= -x.shape()[d] && i < x.shape()[d], ShapeError, "index_select(): index ", i,
              " out of range for dimension ", dim, " of shape ", to_string(x.shape()));
    if (i < 0) i += x.shape()[d];
  }
  return autograd::record(kernels::index_select(x.value(), d, indices), "index_select", {&x},
                          [d, indices](autograd::Node<T>& n) {
                            Tensor<T> g = Tensor<T>::zeros(n.input_shape(0));
                            kernels::index_add(g, d, indices, n.grad);
                            ops::detail::send(n, 0, std::move(g));
                          });
}

/// Joins tensors along `dim`; all other sizes must agree. Takes a vector, an initializer
/// list (`concat({a, b}, 1)`, which allocates nothing under NoGradGuard) or any span.
template <std::floating_point T>
Var<T> concat(std::span<const Var<T>> xs, index_t dim) {
  FEC_CHECK(!xs.empty(), ValueError, "concat(): needs at least one tensor");
  const Shape& first = xs.front().shape();
  const index_t d = normalize_dim(dim, static_cast<index_t>(first.size()), "concat()");
  for (const auto& x : xs) {
    bool ok = x.dim() == static_cast<index_t>(first.size());
    for (index_t k = 0; ok && k < x.dim(); ++k) ok = k == d || x.shape()[k] == first[k];
    FEC_CHECK(ok, ShapeError, "concat(): shapes ", to_string(first), " and ", to_string(x.shape()),
              " differ outside dimension ", dim);
  }
  Tensor<T> value = kernels::concat<T>(xs, d, [](const Var<T>& v) -> const Tensor<T>& { return v.value(); });
  return autograd::record(std::move(value), "concat", xs, [d](autograd::Node<T>& n) {
    index_t pos = 0;
    for (std::size_t i = 0; i < n.num_inputs(); ++i) {
      const index_t len = n.input_shape(i)[d];
      if (n.input_needs_grad(i)) ops::detail::send(n, i, kernels::slice(n.grad, d, pos, pos + len, 1));
      pos += len;
    }
  });
}
template <std::floating_point T>
Var<T> concat(const std::vector<Var<T>>& xs, index_t dim) {
  return concat(std::span<const Var<T>>(xs), dim);
}
template <std::floating_point T>
Var<T> concat(std::initializer_list<Var<T>> xs, index_t dim) {
  return concat(std::span<const Var<T>>(xs.begin(), xs.size()), dim);
}

/// Stacks same-shaped tensors along a new dimension `dim` (a vector, an initializer list
/// or a span).
template <std::floating_point T>
Var<T> stack(std::span<const Var<T>> xs, index_t dim) {
  FEC_CHECK(!xs.empty(), ValueError, "stack(): needs at least one tensor");
  std::vector<Var<T>> expanded;
  expanded.reserve(xs.size());
  for (const auto& x : xs) {
    FEC_CHECK(x.shape() == xs.front().shape(), ShapeError, "stack(): shapes ", to_string(xs.front().shape()),
              " and ", to_string(x.shape()), " differ");
    expanded.push_back(unsqueeze(x, dim));
  }
  return concat(expanded, dim);
}
template <std::floating_point T>
Var<T> stack(const std::vector<Var<T>>& xs, index_t dim) {
  return stack(std::span<const Var<T>>(xs), dim);
}
template <std::floating_point T>
Var<T> stack(std::initializer_list<Var<T>> xs, index_t dim) {
  return stack(std::span<const Var<T>>(xs.begin(), xs.size()), dim);
}

/// Splits `dim` into consecutive pieces of the given sizes, which must add up to its size
/// (torch.split with a list of sizes). Each piece is a slice with its own gradient.
template <std::floating_point T>
std::vector<Var<T>> split(const Var<T>& x, const std::vector<index_t>& sizes, index_t dim = 0) {
  const index_t d = normalize_dim(dim, x.dim(), "split()");
  index_t total = 0;
  for (index_t s : sizes) {
    FEC_CHECK(s >= 0, ValueError, "split(): sizes must be >= 0, got ", s);
    total += s;
  }
  FEC_CHECK(total == x.shape()[d], ShapeError, "split(): sizes add up to ", total, ", but dimension ", dim,
            " of shape ", to_string(x.shape()), " has size ", x.shape()[d]);
  std::vector<Var<T>> out;
  out.reserve(sizes.size());
  index_t pos = 0;
  for (index_t s : sizes) {
    out.push_back(slice(x, d, pos, pos + s));
    pos += s;
  }
  return out;
}
/// split(x, {2, 3}, dim): a braced list is a list of sizes.
template <std::floating_point T>
std::vector<Var<T>> split(const Var<T>& x, std::initializer_list<index_t> sizes, index_t dim = 0) {
  return split(x, std::vector<index_t>(sizes), dim);
}
/// Pieces of `split_size` along `dim`, the last one smaller when the size does not divide
/// (torch.split with an int): ceil(n / split_size) pieces, one empty piece when n = 0.
template <std::floating_point T>
std::vector<Var<T>> split(const Var<T>& x, index_t split_size, index_t dim = 0) {
  const index_t d = normalize_dim(dim, x.dim(), "split()");
  const index_t n = x.shape()[d];
  FEC_CHECK(split_size > 0 || (split_size == 0 && n == 0), ValueError, "split(): split_size must be positive, got ",
            split_size, " for dimension ", dim, " of shape ", to_string(x.shape()));
  std::vector<index_t> sizes;
  if (n == 0) sizes.push_back(0);
  for (index_t pos = 0; pos < n; pos += split_size) sizes.push_back(std::min(split_size, n - pos));
  return split(x, sizes, d);
}

/// torch.chunk: at most `chunks` pieces of ceil(n / chunks) along `dim` (fewer when the
/// size runs out first; `chunks` empty pieces when n = 0).
template <std::floating_point T>
std::vector<Var<T>> chunk(const Var<T>& x, index_t chunks, index_t dim = 0) {
  FEC_CHECK(chunks > 0, ValueError, "chunk(): chunks must be positive, got ", chunks);
  const index_t d = normalize_dim(dim, x.dim(), "chunk()");
  const index_t n = x.shape()[d];
  if (n == 0) return split(x, std::vector<index_t>(static_cast<std::size_t>(chunks), 0), d);
  return split(x, (n + chunks - 1) / chunks, d);
}

/// torch.Tensor.repeat: tiles x repeats[k] times along dim k. repeats may be longer than
/// the rank (x is read with leading size-1 dims), not shorter. The gradient sums the tiles.
template <std::floating_point T>
Var<T> repeat(const Var<T>& x, const std::vector<index_t>& repeats) {
  const index_t r = static_cast<index_t>(repeats.size()), rank = x.dim();
  FEC_CHECK(r >= rank, ShapeError, "repeat(): ", r, " repeat counts for a rank-", rank, " tensor of shape ",
            to_string(x.shape()), "; give at least one per dimension");
  // x as [1, s0, 1, s1, ...] broadcast to [r0, s0, r1, s1, ...], then merged to [r0 s0, ...].
  Shape tiled_from, tiled, out_shape;
  for (index_t k = 0; k < r; ++k) {
    FEC_CHECK(repeats[k] >= 0, ValueError, "repeat(): repeat counts must be >= 0, got ", repeats[k]);
    const index_t s = k < r - rank ? 1 : x.shape()[k - (r - rank)];
    tiled_from.push_back(1);
    tiled_from.push_back(s);
    tiled.push_back(repeats[k]);
    tiled.push_back(s);
    index_t size = 0;
    FEC_CHECK(!__builtin_mul_overflow(repeats[k], s, &size), ValueError, "repeat(): ", repeats[k], " x ", s,
              " overflows at dim ", k);
    out_shape.push_back(size);
  }
  checked_numel(out_shape, "repeat()");
  Tensor<T> out = kernels::broadcast_to(x.value().reshape(tiled_from), tiled).reshape(out_shape);
  return autograd::record(std::move(out), "repeat", {&x}, [tiled_from, tiled](autograd::Node<T>& n) {
    const Shape& in = n.input_shape(0);
    ops::detail::send(n, 0, kernels::sum_to(n.grad.reshape(tiled), tiled_from).reshape(in));
  });
}
/// repeat(x, {2, 3}).
template <std::floating_point T>
Var<T> repeat(const Var<T>& x, std::initializer_list<index_t> repeats) {
  return repeat(x, std::vector<index_t>(repeats));
}

/// Broadcasts to `shape` (a materialised copy); the gradient is summed back.
template <std::floating_point T>
Var<T> broadcast_to(const Var<T>& x, const Shape& shape) {
  return autograd::record(kernels::broadcast_to(x.value(), shape), "broadcast_to", {&x},
                          [](autograd::Node<T>& n) { ops::detail::send(n, 0, n.grad); });
}

}  // namespace fec
