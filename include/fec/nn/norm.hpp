// fec/nn/norm.hpp: normalisation layers with torch.nn's definitions and defaults:
// BatchNorm1d/2d/3d, GroupNorm and LayerNorm, and their functional forms batch_norm(),
// group_norm() and layer_norm() (torch.nn.functional's argument order).
//
//   y = (x - E[x]) / sqrt(Var[x] + eps) * weight + bias
//
// with the biased variance in the normalisation. BatchNorm takes its statistics per
// channel over (N, spatial) and, in training, updates the running estimates with
// PyTorch's rule running = (1 - m) running + m batch, using the unbiased batch variance
// (momentum m = 0.1; with momentum = nullopt the cumulative average m = 1 / batches).
// GroupNorm normalises each (sample, group of C/G channels); LayerNorm each sample over
// the trailing `normalized_shape` dims. Both share one kernel: x seen as [N, G, Cg, S]
// with statistics per (n, g) row and the affine parameters indexed by channel g*Cg + c
// (LayerNorm is G = 1, Cg = prod(normalized_shape), S = 1).
//
// Every forward and backward is one fused pass over raw buffers (no op composition):
// statistics are summed in blocks with Eigen and accumulated in double, and the closed-form
// backward dx = rstd * (w g - mean(w g) - xhat * mean(w g xhat)) is applied in place.
// Parameter gradients are reduced per channel in a fixed order, so results do not depend
// on the thread count.
#pragma once

#include <array>
#include <span>

#include <cmath>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "fec/core/parallel.hpp"
#include "fec/nn/module.hpp"
#include "fec/ops/detail.hpp"

namespace fec {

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

/// x seen as [n, groups, per_group, inner]; statistics per (n, group) row of
/// per_group * inner contiguous elements, affine parameters per channel (groups * per_group).
struct GroupedNormView {
  index_t n = 0, groups = 1, per_group = 0, inner = 1;
  index_t rows() const { return n * groups; }
  index_t row_size() const { return per_group * inner; }
  index_t channels() const { return groups * per_group; }
};

/// Forward: y, and per-row mean and 1/sqrt(var + eps) (kept for backward).
template <class T>
void grouped_norm_forward(const T* x, const T* w, const T* b, T* y, T* mean, T* rstd, const GroupedNormView& v,
                          double eps) {
  const index_t d = v.row_size();
  parallel_for(0, v.rows(), std::max<index_t>(1, 16384 / std::max<index_t>(d, 1)), [&](index_t lo, index_t hi) {
    for (index_t r = lo; r < hi; ++r) {
      const T* xr = x + r * d;
      T* yr = y + r * d;
      const T m = static_cast<T>(norm_sum(xr, d) / static_cast<double>(d));
      const double var = norm_sum_sq_dev(xr, d, m) / static_cast<double>(d);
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
        norm_affine(xr + k * v.inner, yr + k * v.inner, v.inner, scale, shift);
      }
    }
  });
}

/// dx from the output gradient g (w may be null: weight 1).
template <class T>
void grouped_norm_backward_input(const T* g, const T* x, const T* w, const T* mean, const T* rstd, T* dx,
                                 const GroupedNormView& v) {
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
          s1 = norm_sum(gr, d);
          s2 = norm_dot_dev(gr, xr, d, m);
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
        s1 += wk * norm_sum(gr + k * v.inner, v.inner);
        s2 += wk * norm_dot_dev(gr + k * v.inner, xr + k * v.inner, v.inner, m);
      }
      const double c_unit = double(rs) * rs * rs * s2 * inv_d;
      const double d_unit = -double(rs) * s1 * inv_d + double(m) * c_unit;
      for (index_t k = 0; k < v.per_group; ++k) {
        const T wk = w ? w[c0 + k] : T(1);
        norm_backward_apply(gr + k * v.inner, xr + k * v.inner, dxr + k * v.inner, v.inner, wk * rs,
                            static_cast<T>(c_unit), static_cast<T>(d_unit));
      }
    }
  });
}

/// dweight[c] = sum over n of g * xhat, dbias[c] = sum of g (either may be null).
template <class T>
void grouped_norm_backward_affine(const T* g, const T* x, const T* mean, const T* rstd, T* dw, T* db,
                                  const GroupedNormView& v) {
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
        if (dw) sw += double(rstd[r]) * norm_dot_dev(g + off, x + off, v.inner, mean[r]);
        if (db) sb += norm_sum(g + off, v.inner);
      }
      if (dw) dw[c] = static_cast<T>(sw);
      if (db) db[c] = static_cast<T>(sb);
    }
  });
}

/// The autograd op behind group_norm() and layer_norm(): x, optional weight and bias.
template <std::floating_point T>
Var<T> grouped_norm(const Var<T>& x, const Var<T>* weight, const Var<T>* bias, const GroupedNormView& v, double eps,
                    const char* op) {
  Tensor<T> y = Tensor<T>::empty(x.shape());
  Tensor<T> mean = Tensor<T>::empty({v.rows()}), rstd = Tensor<T>::empty({v.rows()});
  grouped_norm_forward(x.value().data(), weight ? weight->value().data() : nullptr,
                       bias ? bias->value().data() : nullptr, y.data(), mean.data(), rstd.data(), v, eps);
  std::array<Var<T>, 3> inputs{x};  // x, then weight and bias when given (no heap: inference path)
  std::size_t count = 1;
  const int wi = weight ? static_cast<int>(count) : -1;
  if (weight) inputs[count++] = *weight;
  const int bi = bias ? static_cast<int>(count) : -1;
  if (bias) inputs[count++] = *bias;
  return autograd::record(std::move(y), op, std::span<const Var<T>>(inputs.data(), count), [v, wi, bi, mean, rstd](autograd::Node<T>& n) {
    const T* g = n.grad.data();
    const T* xv = n.input_value(0).data();
    const T* w = wi >= 0 ? n.input_value(wi).data() : nullptr;
    if (n.input_needs_grad(0)) {
      Tensor<T> dx = Tensor<T>::empty(n.grad.shape());
      grouped_norm_backward_input(g, xv, w, mean.data(), rstd.data(), dx.data(), v);
      ops::detail::send(n, 0, std::move(dx));
    }
    const bool need_w = wi >= 0 && n.input_needs_grad(wi), need_b = bi >= 0 && n.input_needs_grad(bi);
    if (need_w || need_b) {
      Tensor<T> dw, db;
      if (need_w) dw = Tensor<T>::empty(n.input_shape(wi));
      if (need_b) db = Tensor<T>::empty(n.input_shape(bi));
      grouped_norm_backward_affine(g, xv, mean.data(), rstd.data(), need_w ? dw.data() : nullptr,
                                   need_b ? db.data() : nullptr, v);
      if (need_w) ops::detail::send(n, wi, std::move(dw));
      if (need_b) ops::detail::send(n, bi, std::move(db));
    }
  });
}

/// Per-channel statistics and affine application of batch norm on x seen as [n, c, s].
struct BatchNormView {
  index_t n = 0, c = 0, s = 1;
  index_t count() const { return n * s; }
};

}  // namespace detail

/// torch.nn.functional.layer_norm: normalises over the trailing dims `normalized_shape`;
/// weight and bias (optional) have that shape.
template <std::floating_point T>
Var<T> layer_norm(const Var<T>& x, const Shape& normalized_shape, const Var<T>* weight = nullptr,
                  const Var<T>* bias = nullptr, double eps = 1e-5) {
  const index_t k = static_cast<index_t>(normalized_shape.size());
  FEC_CHECK(k >= 1, ValueError, "layer_norm(): normalized_shape must have at least one dim");
  FEC_CHECK(x.dim() >= k && Shape(x.shape().end() - k, x.shape().end()) == normalized_shape, ShapeError,
            "layer_norm(): expected input [..., ", to_string(normalized_shape).substr(1), ", got ",
            to_string(x.shape()));
  FEC_CHECK(eps >= 0, ValueError, "layer_norm(): eps must be >= 0, got ", eps);
  for (const Var<T>* p : {weight, bias})
    if (p)
      FEC_CHECK(p->shape() == normalized_shape, ShapeError, "layer_norm(): weight and bias must have shape ",
                to_string(normalized_shape), ", got ", to_string(p->shape()));
  const index_t d = fec::numel(normalized_shape);
  detail::GroupedNormView v{.n = d > 0 ? x.numel() / d : 0, .groups = 1, .per_group = d, .inner = 1};
  return detail::grouped_norm(x, weight, bias, v, eps, "layer_norm");
}
template <std::floating_point T>
Var<T> layer_norm(const Var<T>& x, const Shape& normalized_shape, const Var<T>& weight, const Var<T>& bias,
                  double eps = 1e-5) {
  return layer_norm(x, normalized_shape, &weight, &bias, eps);
}

/// torch.nn.functional.group_norm: x [N, C, *], statistics per sample and group of
/// C / num_groups channels; weight and bias (optional) are [C].
template <std::floating_point T>
Var<T> group_norm(const Var<T>& x, index_t num_groups, const Var<T>* weight = nullptr, const Var<T>* bias = nullptr,
                  double eps = 1e-5) {
  FEC_CHECK(x.dim() >= 2, ShapeError, "group_norm(): expected input (N, C, *) of rank >= 2, got ",
            to_string(x.shape()));
  const index_t c = x.shape()[1];
  FEC_CHECK(num_groups >= 1 && c % num_groups == 0, ValueError, "group_norm(): num_groups ", num_groups,
            " must divide the ", c, " channels of input ", to_string(x.shape()));
  FEC_CHECK(eps >= 0, ValueError, "group_norm(): eps must be >= 0, got ", eps);
  for (const Var<T>* p : {weight, bias})
    if (p)
      FEC_CHECK(p->dim() == 1 && p->shape()[0] == c, ShapeError, "group_norm(): weight and bias must be [", c,
                "], got ", to_string(p->shape()));
  const index_t n = x.shape()[0], s = c > 0 && n > 0 ? x.numel() / (n * c) : 0;
  detail::GroupedNormView v{.n = n, .groups = num_groups, .per_group = c / num_groups, .inner = s};
  return detail::grouped_norm(x, weight, bias, v, eps, "group_norm");
}
template <std::floating_point T>
Var<T> group_norm(const Var<T>& x, index_t num_groups, const Var<T>& weight, const Var<T>& bias,
                  double eps = 1e-5) {
  return group_norm(x, num_groups, &weight, &bias, eps);
}

/// torch.nn.functional.batch_norm: x [N, C, *]; statistics per channel over N and *.
/// training: normalise with the batch statistics and, when running_mean/running_var are
/// given, update them in place (running = (1 - momentum) running + momentum batch, the
/// unbiased variance for running_var). Not training: normalise with the running
/// statistics, which must be given. weight and bias are optional [C].
template <std::floating_point T>
Var<T> batch_norm(const Var<T>& x, Tensor<T>* running_mean, Tensor<T>* running_var, const Var<T>* weight,
                  const Var<T>* bias, bool training, double momentum = 0.1, double eps = 1e-5) {
  FEC_CHECK(x.dim() >= 2, ShapeError, "batch_norm(): expected input (N, C, *) of rank >= 2, got ",
            to_string(x.shape()));
  const index_t c = x.shape()[1];
  const detail::BatchNormView v{.n = x.shape()[0], .c = c, .s = c > 0 && x.shape()[0] > 0 ? x.numel() / (x.shape()[0] * c) : 0};
  FEC_CHECK((running_mean == nullptr) == (running_var == nullptr), ValueError,
            "batch_norm(): give both running_mean and running_var or neither");
  FEC_CHECK(training || running_mean, ValueError,
            "batch_norm(): evaluation mode (training = false) needs running_mean and running_var");
  for (const Tensor<T>* r : {running_mean, running_var})
    if (r)
      FEC_CHECK(r->shape() == Shape{c}, ShapeError, "batch_norm(): running statistics must be [", c, "] for input ",
                to_string(x.shape()), ", got ", to_string(r->shape()));
  for (const Var<T>* p : {weight, bias})
    if (p)
      FEC_CHECK(p->dim() == 1 && p->shape()[0] == c, ShapeError, "batch_norm(): weight and bias must be [", c,
                "] for input ", to_string(x.shape()), ", got ", to_string(p->shape()));
  FEC_CHECK(!training || v.count() > 1, ValueError,
            "batch_norm(): expected more than 1 value per channel when training, got input ", to_string(x.shape()));
  FEC_CHECK(eps >= 0 && momentum >= 0 && momentum <= 1, ValueError, "batch_norm(): need eps >= 0 and momentum in [0, 1], got eps ",
            eps, ", momentum ", momentum);

  Tensor<T> y = Tensor<T>::empty(x.shape());
  Tensor<T> mean = Tensor<T>::empty({c}), rstd = Tensor<T>::empty({c});
  const T* px = x.value().data();
  const T* pw = weight ? weight->value().data() : nullptr;
  const T* pb = bias ? bias->value().data() : nullptr;
  T* py = y.data();
  T* prm = running_mean ? running_mean->data() : nullptr;
  T* prv = running_var ? running_var->data() : nullptr;
  const index_t m = v.count();
  parallel_for(0, c, 1, [&](index_t lo, index_t hi) {
    for (index_t ch = lo; ch < hi; ++ch) {
      T mu, rs;
      if (training) {
        double s = 0;
        for (index_t i = 0; i < v.n; ++i) s += detail::norm_sum(px + (i * c + ch) * v.s, v.s);
        mu = static_cast<T>(s / static_cast<double>(m));
        double ss = 0;
        for (index_t i = 0; i < v.n; ++i) ss += detail::norm_sum_sq_dev(px + (i * c + ch) * v.s, v.s, mu);
        const double var = ss / static_cast<double>(m);
        rs = static_cast<T>(1.0 / std::sqrt(var + eps));
        if (prm) {
          prm[ch] = static_cast<T>((1 - momentum) * prm[ch] + momentum * double(mu));
          prv[ch] = static_cast<T>((1 - momentum) * prv[ch] + momentum * ss / static_cast<double>(m - 1));
        }
      } else {
        mu = prm[ch];
        rs = static_cast<T>(1.0 / std::sqrt(double(prv[ch]) + eps));
      }
      mean[ch] = mu;
      rstd[ch] = rs;
      const T scale = rs * (pw ? pw[ch] : T(1));
      const T shift = (pb ? pb[ch] : T(0)) - mu * scale;
      for (index_t i = 0; i < v.n; ++i)
        detail::norm_affine(px + (i * c + ch) * v.s, py + (i * c + ch) * v.s, v.s, scale, shift);
    }
  });

  std::array<Var<T>, 3> inputs{x};  // x, then weight and bias when given (no heap: inference path)
  std::size_t count = 1;
  const int wi = weight ? static_cast<int>(count) : -1;
  if (weight) inputs[count++] = *weight;
  const int bi = bias ? static_cast<int>(count) : -1;
  if (bias) inputs[count++] = *bias;
  return autograd::record(std::move(y), "batch_norm", std::span<const Var<T>>(inputs.data(), count), [v, wi, bi, training, mean, rstd](autograd::Node<T>& n) {
    const T* g = n.grad.data();
    const T* xv = n.input_value(0).data();
    const T* w = wi >= 0 ? n.input_value(wi).data() : nullptr;
    const bool need_x = n.input_needs_grad(0);
    const bool need_w = wi >= 0 && n.input_needs_grad(wi), need_b = bi >= 0 && n.input_needs_grad(bi);
    Tensor<T> dx, dw, db;
    if (need_x) dx = Tensor<T>::empty(n.grad.shape());
    if (need_w) dw = Tensor<T>::empty({v.c});
    if (need_b) db = Tensor<T>::empty({v.c});
    const double inv_m = 1.0 / static_cast<double>(v.count());
    parallel_for(0, v.c, 1, [&](index_t lo, index_t hi) {
      for (index_t ch = lo; ch < hi; ++ch) {
        const T mu = mean[ch], rs = rstd[ch];
        double sg = 0, sgx = 0;  // sum(g), sum(g (x - mean))
        for (index_t i = 0; i < v.n; ++i) {
          const index_t off = (i * v.c + ch) * v.s;
          sg += detail::norm_sum(g + off, v.s);
          sgx += detail::norm_dot_dev(g + off, xv + off, v.s, mu);
        }
        if (need_w) dw[ch] = static_cast<T>(sgx * rs);
        if (need_b) db[ch] = static_cast<T>(sg);
        if (!need_x) continue;
        const double wr = (w ? double(w[ch]) : 1.0) * rs;
        // training: dx = w rs (g - mean(g) - xhat mean(g xhat)); eval: dx = w rs g.
        const double cx = training ? wr * rs * rs * sgx * inv_m : 0.0;
        const double d0 = training ? -wr * sg * inv_m + double(mu) * cx : 0.0;
        for (index_t i = 0; i < v.n; ++i) {
          const index_t off = (i * v.c + ch) * v.s;
          detail::norm_backward_apply(g + off, xv + off, dx.data() + off, v.s, static_cast<T>(wr),
                                      static_cast<T>(cx), static_cast<T>(d0));
        }
      }
    });
    if (need_x) ops::detail::send(n, 0, std::move(dx));
    if (need_w) ops::detail::send(n, wi, std::move(dw));
    if (need_b) ops::detail::send(n, bi, std::move(db));
  });
}

namespace nn {

struct BatchNormOptions {
  index_t num_features = 0;
  double eps = 1e-5;
  /// nullopt: cumulative moving average (momentum 1 / num_batches_tracked), as torch's None.
  std::optional<double> momentum = 0.1;
  bool affine = true;
  bool track_running_stats = true;
};

/// torch.nn.BatchNorm{1,2,3}d. State names: weight, bias, running_mean, running_var,
/// num_batches_tracked (a scalar counter, stored in T; exact up to 2^24 batches in float).
/// Training mode uses (and with track_running_stats updates) batch statistics; evaluation
/// mode uses the running ones (or batch statistics when track_running_stats is false).
template <std::floating_point T, int SpatialDims>
class BatchNormNd : public Module {
 public:
  using Options = BatchNormOptions;

  BatchNormNd() = default;
  explicit BatchNormNd(const Options& opt) : options_(opt) {
    FEC_CHECK(opt.num_features > 0, ValueError, name(), ": num_features must be positive, got ", opt.num_features);
    FEC_CHECK(opt.eps >= 0, ValueError, name(), ": eps must be >= 0, got ", opt.eps);
    FEC_CHECK(!opt.momentum || (*opt.momentum >= 0 && *opt.momentum <= 1), ValueError, name(),
              ": momentum must be in [0, 1], got ", opt.momentum.value_or(0));
    const index_t c = opt.num_features;
    if (opt.affine) {
      weight_ = Parameter<T>(Tensor<T>::ones({c}));
      bias_ = Parameter<T>(Tensor<T>::zeros({c}));
    }
    if (opt.track_running_stats) {
      running_mean_ = Buffer<T>(Tensor<T>::zeros({c}));
      running_var_ = Buffer<T>(Tensor<T>::ones({c}));
      num_batches_tracked_ = Buffer<T>(Tensor<T>::zeros({}));
    }
  }

  Var<T> forward(const Var<T>& x) {
    if constexpr (SpatialDims == 1)
      FEC_CHECK(x.dim() == 2 || x.dim() == 3, ShapeError,
                "BatchNorm1d::forward(): expected rank-2 (N,C) or rank-3 (N,C,L) input, got ", to_string(x.shape()));
    else
      FEC_CHECK(x.dim() == SpatialDims + 2, ShapeError, name(), "::forward(): expected rank-", SpatialDims + 2,
                " input ", SpatialDims == 2 ? "(N,C,H,W)" : "(N,C,D,H,W)", ", got ", to_string(x.shape()));
    FEC_CHECK(x.shape()[1] == options_.num_features, ShapeError, name(), "::forward(): expected ",
              options_.num_features, " channels (dim 1), got input ", to_string(x.shape()));
    const bool track = options_.track_running_stats;
    const bool use_batch_stats = is_training() || !track;
    const bool update = is_training() && track;
    const double nbt = track ? double(num_batches_tracked_.value()[0]) : 0.0;
    const double factor = update ? options_.momentum.value_or(1.0 / (nbt + 1)) : 0.0;
    Tensor<T>* rm = track && (update || !use_batch_stats) ? &running_mean_.mutable_value() : nullptr;
    Tensor<T>* rv = rm ? &running_var_.mutable_value() : nullptr;
    Var<T> y = batch_norm(x, rm, rv, weight_.defined() ? &weight_.var() : nullptr,
                          bias_.defined() ? &bias_.var() : nullptr, use_batch_stats, factor, options_.eps);
    if (update) num_batches_tracked_.mutable_value()[0] += T(1);
    return y;
  }
  Var<T> operator()(const Var<T>& x) { return forward(x); }

  void visit(Visitor<T>& v) {
    v.parameter("weight", weight_);
    v.parameter("bias", bias_);
    v.buffer("running_mean", running_mean_);
    v.buffer("running_var", running_var_);
    v.buffer("num_batches_tracked", num_batches_tracked_);
  }

  const Options& options() const { return options_; }
  Parameter<T>& weight() { return weight_; }
  Parameter<T>& bias() { return bias_; }
  const Parameter<T>& weight() const { return weight_; }
  const Parameter<T>& bias() const { return bias_; }
  Buffer<T>& running_mean() { return running_mean_; }
  Buffer<T>& running_var() { return running_var_; }
  Buffer<T>& num_batches_tracked() { return num_batches_tracked_; }
  const Buffer<T>& running_mean() const { return running_mean_; }
  const Buffer<T>& running_var() const { return running_var_; }
  const Buffer<T>& num_batches_tracked() const { return num_batches_tracked_; }

 private:
  static constexpr const char* name() {
    return SpatialDims == 1 ? "BatchNorm1d" : SpatialDims == 2 ? "BatchNorm2d" : "BatchNorm3d";
  }
  Options options_;
  Parameter<T> weight_, bias_;
  Buffer<T> running_mean_, running_var_, num_batches_tracked_;
};

template <std::floating_point T = float>
using BatchNorm1d = BatchNormNd<T, 1>;
template <std::floating_point T = float>
using BatchNorm2d = BatchNormNd<T, 2>;
template <std::floating_point T = float>
using BatchNorm3d = BatchNormNd<T, 3>;

struct GroupNormOptions {
  index_t num_groups = 0;
  index_t num_channels = 0;
  double eps = 1e-5;
  bool affine = true;
};

/// torch.nn.GroupNorm: weight (ones) and bias (zeros) of [num_channels] when affine.
template <std::floating_point T = float>
class GroupNorm : public Module {
 public:
  using Options = GroupNormOptions;

  GroupNorm() = default;
  explicit GroupNorm(const Options& opt) : options_(opt) {
    FEC_CHECK(opt.num_groups > 0 && opt.num_channels > 0 && opt.num_channels % opt.num_groups == 0, ValueError,
              "GroupNorm: num_groups must be positive and divide num_channels, got num_groups=", opt.num_groups,
              " num_channels=", opt.num_channels);
    FEC_CHECK(opt.eps >= 0, ValueError, "GroupNorm: eps must be >= 0, got ", opt.eps);
    if (opt.affine) {
      weight_ = Parameter<T>(Tensor<T>::ones({opt.num_channels}));
      bias_ = Parameter<T>(Tensor<T>::zeros({opt.num_channels}));
    }
  }

  /// x [N, C, *] -> same shape.
  Var<T> forward(const Var<T>& x) const {
    FEC_CHECK(x.dim() >= 2 && x.shape()[1] == options_.num_channels, ShapeError,
              "GroupNorm::forward(): expected input (N, ", options_.num_channels, ", *), got ", to_string(x.shape()));
    return group_norm(x, options_.num_groups, weight_.defined() ? &weight_.var() : nullptr,
                      bias_.defined() ? &bias_.var() : nullptr, options_.eps);
  }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }

  void visit(Visitor<T>& v) {
    v.parameter("weight", weight_);
    v.parameter("bias", bias_);
  }

  const Options& options() const { return options_; }
  Parameter<T>& weight() { return weight_; }
  Parameter<T>& bias() { return bias_; }
  const Parameter<T>& weight() const { return weight_; }
  const Parameter<T>& bias() const { return bias_; }

 private:
  Options options_;
  Parameter<T> weight_, bias_;
};

struct LayerNormOptions {
  Shape normalized_shape;
  double eps = 1e-5;
  bool elementwise_affine = true;
  bool bias = true;  // torch >= 2.1: elementwise_affine without the bias
};

/// torch.nn.LayerNorm over the trailing dims normalized_shape; weight (ones) and bias
/// (zeros) of that shape when elementwise_affine.
template <std::floating_point T = float>
class LayerNorm : public Module {
 public:
  using Options = LayerNormOptions;

  LayerNorm() = default;
  explicit LayerNorm(const Options& opt) : options_(opt) {
    FEC_CHECK(!opt.normalized_shape.empty(), ValueError, "LayerNorm: normalized_shape must have at least one dim");
    for (index_t d : opt.normalized_shape)
      FEC_CHECK(d > 0, ValueError, "LayerNorm: normalized_shape sizes must be positive, got ",
                to_string(opt.normalized_shape));
    FEC_CHECK(opt.eps >= 0, ValueError, "LayerNorm: eps must be >= 0, got ", opt.eps);
    if (opt.elementwise_affine) {
      weight_ = Parameter<T>(Tensor<T>::ones(opt.normalized_shape));
      if (opt.bias) bias_ = Parameter<T>(Tensor<T>::zeros(opt.normalized_shape));
    }
  }
  /// LayerNorm over the last dim of size `features`.
  explicit LayerNorm(index_t features) : LayerNorm(Options{.normalized_shape = {features}}) {}

  Var<T> forward(const Var<T>& x) const {
    const Shape& ns = options_.normalized_shape;
    const index_t k = static_cast<index_t>(ns.size());
    FEC_CHECK(x.dim() >= k && Shape(x.shape().end() - k, x.shape().end()) == ns, ShapeError,
              "LayerNorm::forward(): expected input [..., ", to_string(ns).substr(1), ", got ", to_string(x.shape()));
    return layer_norm(x, ns, weight_.defined() ? &weight_.var() : nullptr, bias_.defined() ? &bias_.var() : nullptr,
                      options_.eps);
  }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }

  void visit(Visitor<T>& v) {
    v.parameter("weight", weight_);
    v.parameter("bias", bias_);
  }

  const Options& options() const { return options_; }
  Parameter<T>& weight() { return weight_; }
  Parameter<T>& bias() { return bias_; }
  const Parameter<T>& weight() const { return weight_; }
  const Parameter<T>& bias() const { return bias_; }

 private:
  Options options_;
  Parameter<T> weight_, bias_;
};

}  // namespace nn

}  // namespace fec
