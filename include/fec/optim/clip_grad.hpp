// fec/optim/clip_grad.hpp: gradient clipping, torch.nn.utils.clip_grad_norm_ and
// clip_grad_value_. Parameters whose gradient is undefined are ignored (torch: grad None).
//
// clip_grad_norm_: the norm of all gradients taken together, as if concatenated,
//   total = (sum_k ||g_k||_p^p)^(1/p)      (p = inf: max_k max |g_k|)
// computed as torch does (the p-norm of the per-tensor p-norms), accumulated in double
// over fixed blocks, so it does not depend on the thread count. Then
//   clip_coef = max_norm / (total + 1e-6)
// and every gradient is multiplied by clip_coef when clip_coef < 1 (torch multiplies by
// min(clip_coef, 1), the same values). Returns total (before clipping).
// TD3 here clips at 5, BC at 1.0 (REFERENCES.md).
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "fec/autograd/var.hpp"
#include "fec/core/error.hpp"
#include "fec/core/parallel.hpp"

namespace fec::optim {

namespace detail {

/// sum of f(x_i) over x_i in [lo, hi), in double: element i goes to partial sum i % 8 (lo a
/// multiple of 8), and the 8 partial sums are added in a fixed order. Eight independent chains
/// instead of one let the adds pipeline and vectorise (one chain waits out the add latency at
/// every element); the order depends only on lo and hi, never on the thread count.
template <std::floating_point T, class F>
double lane_sum(const T* d, index_t lo, index_t hi, F f) {
  constexpr index_t lanes = 8;
  double acc[lanes] = {};
  index_t i = lo;
  for (; i + lanes <= hi; i += lanes)
    for (index_t l = 0; l < lanes; ++l) acc[l] += f(static_cast<double>(d[i + l]));
  for (index_t l = 0; i < hi; ++i, ++l) acc[l] += f(static_cast<double>(d[i]));
  return ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]));
}

/// sum |x|^p over x (p finite), in double, over fixed-size blocks summed in order.
template <std::floating_point T>
double sum_abs_pow(const Tensor<T>& x, double p) {
  constexpr index_t block = index_t{1} << 14;
  const index_t n = x.numel(), blocks = (n + block - 1) / block;
  std::vector<double> partial(static_cast<std::size_t>(blocks), 0.0);
  const T* d = x.data();
  parallel_for(0, blocks, 4, [&](index_t lo, index_t hi) {
    for (index_t b = lo; b < hi; ++b) {
      const index_t start = b * block, end = std::min(n, (b + 1) * block);
      if (p == 2) {
        partial[b] = lane_sum(d, start, end, [](double a) { return a * a; });
      } else if (p == 1) {
        partial[b] = lane_sum(d, start, end, [](double a) { return std::abs(a); });
      } else {
        partial[b] = lane_sum(d, start, end, [p](double a) { return std::pow(std::abs(a), p); });
      }
    }
  });
  double s = 0;
  for (double v : partial) s += v;
  return s;
}

template <std::floating_point T>
double norm_of(const Tensor<T>& x, double p) {
  if (std::isinf(p)) {
    double m = 0;
    for (index_t i = 0; i < x.numel(); ++i) m = std::max(m, std::abs(static_cast<double>(x[i])));
    return m;
  }
  const double s = sum_abs_pow(x, p);
  return p == 2 ? std::sqrt(s) : p == 1 ? s : std::pow(s, 1 / p);
}

template <std::floating_point T>
std::vector<Tensor<T>> defined_grads(const std::vector<Var<T>>& params, const char* call) {
  std::vector<Tensor<T>> grads;
  for (std::size_t i = 0; i < params.size(); ++i) {
    FEC_CHECK(params[i].defined(), ValueError, call, ": parameter ", i, " is an undefined Var");
    if (params[i].grad().defined()) grads.push_back(params[i].grad());  // shares the storage
  }
  return grads;
}

}  // namespace detail

/// Scales the gradients of `params` so that their joint p-norm is at most max_norm;
/// returns the norm before scaling. norm_type: p > 0, or infinity for the max norm.
/// error_if_nonfinite: throw ValueError (changing nothing) when the norm is NaN or inf.
template <std::floating_point T>
T clip_grad_norm_(const std::vector<Var<T>>& params, double max_norm, double norm_type = 2.0,
                  bool error_if_nonfinite = false) {
  FEC_CHECK(max_norm >= 0 && !std::isnan(max_norm), ValueError, "clip_grad_norm_(): max_norm must be >= 0, got ",
            max_norm);
  FEC_CHECK(norm_type > 0, ValueError, "clip_grad_norm_(): norm_type must be > 0 (or infinity), got ", norm_type);
  std::vector<Tensor<T>> grads = detail::defined_grads(params, "clip_grad_norm_()");
  if (grads.empty()) return T(0);
  double total = 0;
  if (std::isinf(norm_type)) {
    for (const auto& g : grads) total = std::max(total, detail::norm_of(g, norm_type));
  } else {
    Tensor<double> norms = Tensor<double>::empty({static_cast<index_t>(grads.size())});
    for (std::size_t k = 0; k < grads.size(); ++k) norms[static_cast<index_t>(k)] = detail::norm_of(grads[k], norm_type);
    total = detail::norm_of(norms, norm_type);
  }
  FEC_CHECK(!error_if_nonfinite || std::isfinite(total), ValueError, "clip_grad_norm_(): the total ", norm_type,
            "-norm of the gradients is ", total, ", which cannot be clipped");
  const double clip_coef = max_norm / (total + 1e-6);
  if (clip_coef < 1 || std::isnan(clip_coef)) {  // torch multiplies by a NaN coefficient too
    const T c = static_cast<T>(clip_coef);
    for (auto& g : grads) {
      T* d = g.data();
      parallel_for(0, g.numel(), index_t{1} << 14, [=](index_t lo, index_t hi) {
        for (index_t i = lo; i < hi; ++i) d[i] = d[i] * c;
      });
    }
  }
  return static_cast<T>(total);
}

/// Index of the first parameter whose gradient holds a NaN or an infinity, or -1 when every
/// defined gradient is finite (the training loops' non-finite guard).
template <std::floating_point T>
index_t first_non_finite_grad(const std::vector<Var<T>>& params) {
  for (std::size_t i = 0; i < params.size(); ++i) {
    const Tensor<T> g = params[i].grad();
    if (!g.defined()) continue;
    for (index_t j = 0; j < g.numel(); ++j)
      if (!std::isfinite(g.data()[j])) return static_cast<index_t>(i);
  }
  return -1;
}

/// Clamps every gradient element of `params` to [-clip_value, clip_value].
template <std::floating_point T>
void clip_grad_value_(const std::vector<Var<T>>& params, double clip_value) {
  FEC_CHECK(clip_value >= 0 && !std::isnan(clip_value), ValueError, "clip_grad_value_(): clip_value must be >= 0, got ",
            clip_value);
  std::vector<Tensor<T>> grads = detail::defined_grads(params, "clip_grad_value_()");
  if (clip_value >= static_cast<double>(std::numeric_limits<T>::max())) return;  // nothing finite exceeds it
  const T hi_v = static_cast<T>(clip_value);
  for (auto& g : grads) {
    T* d = g.data();
    parallel_for(0, g.numel(), index_t{1} << 14, [=](index_t lo, index_t hi) {
      for (index_t i = lo; i < hi; ++i) d[i] = std::clamp(d[i], -hi_v, hi_v);
    });
  }
}

}  // namespace fec::optim
