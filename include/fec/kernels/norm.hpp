// fec/kernels/norm.hpp: normalisation kernels on raw contiguous buffers, no autograd:
// grouped normalisation (GroupNorm, LayerNorm, InstanceNorm), batch normalisation and
// RMS normalisation, each a fused forward and its closed-form backward. The differentiable
// functions on Var (layer_norm, group_norm, batch_norm, instance_norm, rms_norm) are in
// ops/norm.hpp; the modules in nn/norm.hpp.
//
//   y = (x - E[x]) / sqrt(Var[x] + eps) * weight + bias      (biased variance)
//   y = x / sqrt(E[x^2] + eps) * weight                       (RMS)
//
// Grouped normalisation sees x as [N, G, Cg, S] with statistics per (n, g) row and the
// affine parameters indexed by channel g*Cg + c (LayerNorm is G = 1, Cg = prod(normalized
// shape), S = 1; InstanceNorm is G = C, Cg = 1). Statistics are summed in blocks with Eigen
// and accumulated in double; the backward dx = rstd * (w g - mean(w g) - xhat * mean(w g
// xhat)) is applied in one pass. Parameter gradients are reduced per channel in a fixed
// order, so results do not depend on the thread count.
#pragma once

#include <algorithm>
#include <cmath>

#include <Eigen/Core>

#include "fec/core/parallel.hpp"
#include "fec/core/tensor.hpp"

namespace fec::kernels {

namespace detail {

template <class T>
using ConstArrayMap = Eigen::Map<const Eigen::Array<T, Eigen::Dynamic, 1>>;
template <class T>
using ArrayMap = Eigen::Map<Eigen::Array<T, Eigen::Dynamic, 1>>;

/// Blocks summed in T with Eigen's vectorised reduction, blocks accumulated in double.
inline constexpr index_t norm_sum_block = 1024;

template <class T>
double norm_sum(const T* x, index_t n) {
  double s = 0;
  for (index_t i = 0; i < n; i += norm_sum_block)
    s += static_cast<double>(ConstArrayMap<T>(x + i, std::min(norm_sum_block, n - i)).sum());
  return s;
}
/// sum(x^2)
template <class T>
double norm_sum_sq(const T* x, index_t n) {
  double s = 0;
  for (index_t i = 0; i < n; i += norm_sum_block)
    s += static_cast<double>(ConstArrayMap<T>(x + i, std::min(norm_sum_block, n - i)).square().sum());
  return s;
}
/// sum((x - m)^2)
template <class T>
double norm_sum_sq_dev(const T* x, index_t n, T m) {
  double s = 0;
  for (index_t i = 0; i < n; i += norm_sum_block)
    s += static_cast<double>((ConstArrayMap<T>(x + i, std::min(norm_sum_block, n - i)) - m).square().sum());
  return s;
}
/// sum(g * (x - m))
template <class T>
double norm_dot_dev(const T* g, const T* x, index_t n, T m) {
  double s = 0;
  for (index_t i = 0; i < n; i += norm_sum_block) {
    const index_t len = std::min(norm_sum_block, n - i);
    s += static_cast<double>((ConstArrayMap<T>(g + i, len) * (ConstArrayMap<T>(x + i, len) - m)).sum());
  }
  return s;
}
/// y = a x + b over n elements.
template <class T>
void norm_affine(const T* x, T* y, index_t n, T a, T b) {
  ArrayMap<T>(y, n) = ConstArrayMap<T>(x, n) * a + b;
}
/// dx = a g - c x + d over n elements (the closed-form normalisation backward, per channel).
template <class T>
void norm_backward_apply(const T* g, const T* x, T* dx, index_t n, T a, T c, T d) {
  ArrayMap<T>(dx, n) = ConstArrayMap<T>(g, n) * a - ConstArrayMap<T>(x, n) * c + d;
}

}  // namespace detail

/// x seen as [n, groups, per_group, inner]; statistics per (n, group) row of
/// per_group * inner contiguous elements, affine parameters per channel (groups * per_group).
struct GroupedNormView {
  index_t n = 0, groups = 1, per_group = 0, inner = 1;
  index_t rows() const { return n * groups; }
  index_t row_size() const { return per_group * inner; }
  index_t channels() const { return groups * per_group; }
};

/// Forward: y, and per-row mean and 1/sqrt(var + eps) (kept for backward). w, b may be null.
template <class T>
void grouped_norm_forward(const T* x, const T* w, const T* b, T* y, T* mean, T* rstd, const GroupedNormView& v,
                          double eps) {
  using detail::ArrayMap;
  using detail::ConstArrayMap;
  const index_t d = v.row_size();
  parallel_for(0, v.rows(), std::max<index_t>(1, 16384 / std::max<index_t>(d, 1)), [&](index_t lo, index_t hi) {
    for (index_t r = lo; r < hi; ++r) {
      const T* xr = x + r * d;
      T* yr = y + r * d;
      const T m = static_cast<T>(detail::norm_sum(xr, d) / static_cast<double>(d));
      const double var = detail::norm_sum_sq_dev(xr, d, m) / static_cast<double>(d);
      const T rs = static_cast<T>(1.0 / std::sqrt(var + eps));
      mean[r] = m;
      rstd[r] = rs;
      const index_t c0 = (r % v.groups) * v.per_group;
      if (v.inner == 1) {  // LayerNorm (and rank-2 GroupNorm): weight and bias run along the row
        auto yv = ArrayMap<T>(yr, d);
        yv = (ConstArrayMap<T>(xr, d) - m) * rs;
        if (w) yv *= ConstArrayMap<T>(w + c0, d);
        if (b) yv += ConstArrayMap<T>(b + c0, d);
        continue;
      }
      for (index_t k = 0; k < v.per_group; ++k) {
        const T scale = rs * (w ? w[c0 + k] : T(1));
        const T shift = (b ? b[c0 + k] : T(0)) - m * scale;
        detail::norm_affine(xr + k * v.inner, yr + k * v.inner, v.inner, scale, shift);
      }
    }
  });
}

/// dx from the output gradient g (w may be null: weight 1).
template <class T>
void grouped_norm_backward_input(const T* g, const T* x, const T* w, const T* mean, const T* rstd, T* dx,
                                 const GroupedNormView& v) {
  using detail::ArrayMap;
  using detail::ConstArrayMap;
  const index_t d = v.row_size();
  const double inv_d = 1.0 / static_cast<double>(d);
  parallel_for(0, v.rows(), std::max<index_t>(1, 8192 / std::max<index_t>(d, 1)), [&](index_t lo, index_t hi) {
    for (index_t r = lo; r < hi; ++r) {
      const T* gr = g + r * d;
      const T* xr = x + r * d;
      T* dxr = dx + r * d;
      const T m = mean[r], rs = rstd[r];
      const index_t c0 = (r % v.groups) * v.per_group;
      if (v.inner == 1) {
        const T* wr = w ? w + c0 : nullptr;
        const auto gv = ConstArrayMap<T>(gr, d);
        const auto xv = ConstArrayMap<T>(xr, d);
        double s1, s2;  // sum(w g), sum(w g (x - m))
        if (w) {
          const auto wv = ConstArrayMap<T>(wr, d);
          s1 = static_cast<double>((gv * wv).sum());
          s2 = static_cast<double>((gv * wv * (xv - m)).sum());
        } else {
          s1 = detail::norm_sum(gr, d);
          s2 = detail::norm_dot_dev(gr, xr, d, m);
        }
        const double c = double(rs) * rs * rs * s2 * inv_d;
        const T cc = static_cast<T>(c), dd = static_cast<T>(-double(rs) * s1 * inv_d + double(m) * c);
        auto out = ArrayMap<T>(dxr, d);
        if (w) out = gv * ConstArrayMap<T>(wr, d) * rs - xv * cc + dd;
        else out = gv * rs - xv * cc + dd;
        continue;
      }
      double s1 = 0, s2 = 0;
      for (index_t k = 0; k < v.per_group; ++k) {
        const double wk = w ? double(w[c0 + k]) : 1.0;
        s1 += wk * detail::norm_sum(gr + k * v.inner, v.inner);
        s2 += wk * detail::norm_dot_dev(gr + k * v.inner, xr + k * v.inner, v.inner, m);
      }
      const double c_unit = double(rs) * rs * rs * s2 * inv_d;
      const double d_unit = -double(rs) * s1 * inv_d + double(m) * c_unit;
      for (index_t k = 0; k < v.per_group; ++k) {
        const T wk = w ? w[c0 + k] : T(1);
        detail::norm_backward_apply(gr + k * v.inner, xr + k * v.inner, dxr + k * v.inner, v.inner, wk * rs,
                                    static_cast<T>(c_unit), static_cast<T>(d_unit));
      }
    }
  });
}

/// dweight[c] = sum over n of g * xhat, dbias[c] = sum of g (either may be null).
template <class T>
void grouped_norm_backward_affine(const T* g, const T* x, const T* mean, const T* rstd, T* dw, T* db,
                                  const GroupedNormView& v) {
  using detail::ArrayMap;
  using detail::ConstArrayMap;
  const index_t cs = v.channels();
  if (v.inner == 1 && v.groups == 1) {  // LayerNorm: column blocks, rows in order
    parallel_for(0, cs, 256, [&](index_t lo, index_t hi) {
      const index_t len = hi - lo;
      Eigen::Array<T, Eigen::Dynamic, 1> aw = Eigen::Array<T, Eigen::Dynamic, 1>::Zero(len), ab = aw;
      for (index_t r = 0; r < v.rows(); ++r) {
        const auto gv = ConstArrayMap<T>(g + r * cs + lo, len);
        if (dw) aw += gv * (ConstArrayMap<T>(x + r * cs + lo, len) - mean[r]) * rstd[r];
        if (db) ab += gv;
      }
      if (dw) ArrayMap<T>(dw + lo, len) = aw;
      if (db) ArrayMap<T>(db + lo, len) = ab;
    });
    return;
  }
  parallel_for(0, cs, 1, [&](index_t lo, index_t hi) {
    for (index_t c = lo; c < hi; ++c) {
      const index_t grp = c / v.per_group;
      double sw = 0, sb = 0;
      for (index_t n = 0; n < v.n; ++n) {
        const index_t off = (n * cs + c) * v.inner, r = n * v.groups + grp;
        if (dw) sw += double(rstd[r]) * detail::norm_dot_dev(g + off, x + off, v.inner, mean[r]);
        if (db) sb += detail::norm_sum(g + off, v.inner);
      }
      if (dw) dw[c] = static_cast<T>(sw);
      if (db) db[c] = static_cast<T>(sb);
    }
  });
}

/// Unbiased variance of each row given its mean (the running-variance input of instance norm).
template <class T>
void grouped_norm_row_unbiased_var(const T* x, const T* mean, T* var, const GroupedNormView& v) {
  const index_t d = v.row_size();
  for (index_t r = 0; r < v.rows(); ++r)
    var[r] = static_cast<T>(detail::norm_sum_sq_dev(x + r * d, d, mean[r]) / static_cast<double>(d - 1));
}

/// Batch norm on x seen as [n, c, s]: statistics per channel over (n, s).
struct BatchNormView {
  index_t n = 0, c = 0, s = 1;
  index_t count() const { return n * s; }
};

/// Forward. training: batch statistics, and when running_mean/running_var are non-null they
/// are updated in place (running = (1 - momentum) running + momentum batch, the unbiased
/// variance for running_var). Not training: the running statistics (non-null) normalise.
/// mean and rstd receive the statistics used, per channel.
template <class T>
void batch_norm_forward(const T* x, const T* w, const T* b, T* y, T* mean, T* rstd, T* running_mean, T* running_var,
                        const BatchNormView& v, bool training, double momentum, double eps) {
  const index_t c = v.c, m = v.count();
  parallel_for(0, c, 1, [&](index_t lo, index_t hi) {
    for (index_t ch = lo; ch < hi; ++ch) {
      T mu, rs;
      if (training) {
        double s = 0;
        for (index_t i = 0; i < v.n; ++i) s += detail::norm_sum(x + (i * c + ch) * v.s, v.s);
        mu = static_cast<T>(s / static_cast<double>(m));
        double ss = 0;
        for (index_t i = 0; i < v.n; ++i) ss += detail::norm_sum_sq_dev(x + (i * c + ch) * v.s, v.s, mu);
        const double var = ss / static_cast<double>(m);
        rs = static_cast<T>(1.0 / std::sqrt(var + eps));
        if (running_mean) {
          running_mean[ch] = static_cast<T>((1 - momentum) * running_mean[ch] + momentum * double(mu));
          running_var[ch] =
              static_cast<T>((1 - momentum) * running_var[ch] + momentum * ss / static_cast<double>(m - 1));
        }
      } else {
        mu = running_mean[ch];
        rs = static_cast<T>(1.0 / std::sqrt(double(running_var[ch]) + eps));
      }
      mean[ch] = mu;
      rstd[ch] = rs;
      const T scale = rs * (w ? w[ch] : T(1));
      const T shift = (b ? b[ch] : T(0)) - mu * scale;
      for (index_t i = 0; i < v.n; ++i)
        detail::norm_affine(x + (i * c + ch) * v.s, y + (i * c + ch) * v.s, v.s, scale, shift);
    }
  });
}

/// Backward of batch_norm_forward; dx, dw, db may each be null (not wanted), w null (weight 1).
/// training: dx = w rs (g - mean(g) - xhat mean(g xhat)); evaluation: dx = w rs g.
template <class T>
void batch_norm_backward(const T* g, const T* x, const T* w, const T* mean, const T* rstd, T* dx, T* dw, T* db,
                         const BatchNormView& v, bool training) {
  const double inv_m = 1.0 / static_cast<double>(v.count());
  parallel_for(0, v.c, 1, [&](index_t lo, index_t hi) {
    for (index_t ch = lo; ch < hi; ++ch) {
      const T mu = mean[ch], rs = rstd[ch];
      double sg = 0, sgx = 0;  // sum(g), sum(g (x - mean))
      for (index_t i = 0; i < v.n; ++i) {
        const index_t off = (i * v.c + ch) * v.s;
        sg += detail::norm_sum(g + off, v.s);
        sgx += detail::norm_dot_dev(g + off, x + off, v.s, mu);
      }
      if (dw) dw[ch] = static_cast<T>(sgx * rs);
      if (db) db[ch] = static_cast<T>(sg);
      if (!dx) continue;
      const double wr = (w ? double(w[ch]) : 1.0) * rs;
      const double cx = training ? wr * rs * rs * sgx * inv_m : 0.0;
      const double d0 = training ? -wr * sg * inv_m + double(mu) * cx : 0.0;
      for (index_t i = 0; i < v.n; ++i) {
        const index_t off = (i * v.c + ch) * v.s;
        detail::norm_backward_apply(g + off, x + off, dx + off, v.s, static_cast<T>(wr), static_cast<T>(cx),
                                    static_cast<T>(d0));
      }
    }
  });
}

/// RMS norm forward over `rows` rows of `d` contiguous elements: y = x * rstd * w (w of d
/// elements, or null), rstd[r] = 1 / sqrt(mean(x_r^2) + eps).
template <class T>
void rms_norm_forward(const T* x, const T* w, T* y, T* rstd, index_t rows, index_t d, double eps) {
  using detail::ArrayMap;
  using detail::ConstArrayMap;
  parallel_for(0, rows, std::max<index_t>(1, 16384 / std::max<index_t>(d, 1)), [&](index_t lo, index_t hi) {
    for (index_t r = lo; r < hi; ++r) {
      const T* xr = x + r * d;
      const T rs = static_cast<T>(1.0 / std::sqrt(detail::norm_sum_sq(xr, d) / static_cast<double>(d) + eps));
      rstd[r] = rs;
      auto yv = ArrayMap<T>(y + r * d, d);
      yv = ConstArrayMap<T>(xr, d) * rs;
      if (w) yv *= ConstArrayMap<T>(w, d);
    }
  });
}

/// dx = rstd * (w g - xhat * mean(w g xhat)), xhat = x * rstd.
template <class T>
void rms_norm_backward_input(const T* g, const T* x, const T* w, const T* rstd, T* dx, index_t rows, index_t d) {
  using detail::ArrayMap;
  using detail::ConstArrayMap;
  const double inv_d = 1.0 / static_cast<double>(d);
  parallel_for(0, rows, std::max<index_t>(1, 8192 / std::max<index_t>(d, 1)), [&](index_t lo, index_t hi) {
    for (index_t r = lo; r < hi; ++r) {
      const auto gv = ConstArrayMap<T>(g + r * d, d);
      const auto xv = ConstArrayMap<T>(x + r * d, d);
      const T rs = rstd[r];
      double s = 0;  // sum(w g x)
      for (index_t i = 0; i < d; i += detail::norm_sum_block) {
        const index_t len = std::min(detail::norm_sum_block, d - i);
        const auto gb = ConstArrayMap<T>(g + r * d + i, len), xb = ConstArrayMap<T>(x + r * d + i, len);
        s += w ? static_cast<double>((gb * xb * ConstArrayMap<T>(w + i, len)).sum())
               : static_cast<double>((gb * xb).sum());
      }
      const T c = static_cast<T>(double(rs) * rs * rs * s * inv_d);
      auto out = ArrayMap<T>(dx + r * d, d);
      if (w) out = gv * ConstArrayMap<T>(w, d) * rs - xv * c;
      else out = gv * rs - xv * c;
    }
  });
}

/// dw[k] = sum over rows of g * x * rstd (column blocks, rows in order).
template <class T>
void rms_norm_backward_weight(const T* g, const T* x, const T* rstd, T* dw, index_t rows, index_t d) {
  using detail::ArrayMap;
  using detail::ConstArrayMap;
  parallel_for(0, d, 256, [&](index_t lo, index_t hi) {
    const index_t len = hi - lo;
    Eigen::Array<T, Eigen::Dynamic, 1> acc = Eigen::Array<T, Eigen::Dynamic, 1>::Zero(len);
    for (index_t r = 0; r < rows; ++r)
      acc += ConstArrayMap<T>(g + r * d + lo, len) * ConstArrayMap<T>(x + r * d + lo, len) * rstd[r];
    ArrayMap<T>(dw + lo, len) = acc;
  });
}

}  // namespace fec::kernels
