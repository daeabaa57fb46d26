// fec/ops/norm.hpp: differentiable normalisation with torch.nn.functional's definitions and
// argument order: layer_norm (and native_layer_norm, which also returns the per-row mean and
// inverse standard deviation), group_norm, batch_norm, instance_norm and rms_norm. Kernels
// (fused forward, closed-form backward) are in kernels/norm.hpp; the modules in nn/norm.hpp.
//
// batch_norm in training updates the running estimates with PyTorch's rule
// running = (1 - m) running + m batch, with the unbiased batch variance. instance_norm
// normalises each (sample, channel) over its spatial elements; its running estimates (when
// given) move towards the batch mean of the per-instance means and unbiased variances, as
// torch's instance_norm does. rms_norm follows torch >= 2.4: y = x / sqrt(mean(x^2) + eps) * w
// over the trailing normalized_shape, eps defaulting to the machine epsilon of T.
#pragma once

#include <array>
#include <limits>
#include <span>
#include <optional>
#include <type_traits>
#include <vector>

#include "fec/kernels/norm.hpp"
#include "fec/ops/detail.hpp"

namespace fec {

namespace ops::detail {

/// Optional arguments as pointers that take no part in deducing T, so `nullptr` can be
/// passed without naming the type: layer_norm(x, {5}, nullptr, nullptr, 1e-3).
template <std::floating_point T>
using VarPtr = const std::type_identity_t<Var<T>>*;
template <std::floating_point T>
using TensorPtr = std::type_identity_t<Tensor<T>>*;

/// The optional inputs of a norm op gathered into one input list: x first, then weight and
/// bias when given; wi / bi are their positions (-1 when absent). No heap: inference path.
template <std::floating_point T>
struct NormInputs {
  std::array<Var<T>, 3> vars;
  std::size_t count = 1;
  int wi = -1, bi = -1;
  NormInputs(const Var<T>& x, const Var<T>* weight, const Var<T>* bias) : vars{x} {
    if (weight) {
      wi = static_cast<int>(count);
      vars[count++] = *weight;
    }
    if (bias) {
      bi = static_cast<int>(count);
      vars[count++] = *bias;
    }
  }
  std::span<const Var<T>> list() const { return {vars.data(), count}; }
};

/// The autograd op behind layer_norm, group_norm and instance_norm (with input statistics).
/// mean and rstd (one value per row) are kept for backward and copied to *mean_out /
/// *rstd_out when those are given.
template <std::floating_point T>
Var<T> grouped_norm(const Var<T>& x, const Var<T>* weight, const Var<T>* bias, const kernels::GroupedNormView& v,
                    double eps, const char* op, Tensor<T>* mean_out = nullptr, Tensor<T>* rstd_out = nullptr) {
  Tensor<T> y = Tensor<T>::empty(x.shape());
  Tensor<T> mean = Tensor<T>::empty({v.rows()}), rstd = Tensor<T>::empty({v.rows()});
  kernels::grouped_norm_forward(x.value().data(), weight ? weight->value().data() : nullptr,
                                bias ? bias->value().data() : nullptr, y.data(), mean.data(), rstd.data(), v, eps);
  if (mean_out) *mean_out = mean.clone();
  if (rstd_out) *rstd_out = rstd.clone();
  const NormInputs<T> in(x, weight, bias);
  return autograd::record(std::move(y), op, in.list(), [v, wi = in.wi, bi = in.bi, mean, rstd](autograd::Node<T>& n) {
    const T* g = n.grad.data();
    const T* xv = n.input_value(0).data();
    const T* w = wi >= 0 ? n.input_value(wi).data() : nullptr;
    if (n.input_needs_grad(0)) {
      Tensor<T> dx = Tensor<T>::empty(n.grad.shape());
      kernels::grouped_norm_backward_input(g, xv, w, mean.data(), rstd.data(), dx.data(), v);
      send(n, 0, std::move(dx));
    }
    const bool need_w = wi >= 0 && n.input_needs_grad(wi), need_b = bi >= 0 && n.input_needs_grad(bi);
    if (need_w || need_b) {
      Tensor<T> dw, db;
      if (need_w) dw = Tensor<T>::empty(n.input_shape(wi));
      if (need_b) db = Tensor<T>::empty(n.input_shape(bi));
      kernels::grouped_norm_backward_affine(g, xv, mean.data(), rstd.data(), need_w ? dw.data() : nullptr,
                                            need_b ? db.data() : nullptr, v);
      if (need_w) send(n, wi, std::move(dw));
      if (need_b) send(n, bi, std::move(db));
    }
  });
}

/// Checks x [..., normalized_shape] and returns the size of one normalised row.
template <std::floating_point T>
index_t check_trailing(const Var<T>& x, const Shape& normalized_shape, const char* call) {
  const index_t k = static_cast<index_t>(normalized_shape.size());
  FEC_CHECK(k >= 1, ValueError, call, ": normalized_shape must have at least one dim");
  bool ok = x.dim() >= k;
  for (index_t i = 0; ok && i < k; ++i) ok = x.shape()[x.dim() - k + i] == normalized_shape[i];
  FEC_CHECK(ok, ShapeError, call, ": expected input [..., ", to_string(normalized_shape).substr(1), ", got ",
            to_string(x.shape()));
  return fec::numel(normalized_shape);
}

/// Channel-wise parameters (weight, bias, running statistics) must be [c].
template <class P>
void check_per_channel(const P* p, index_t c, const char* call, const char* what, const Shape& input) {
  if (!p) return;
  FEC_CHECK(p->shape().size() == 1 && p->shape()[0] == c, ShapeError, call, ": ", what, " must be [", c,
            "] for input ", to_string(input), ", got ", to_string(p->shape()));
}

}  // namespace ops::detail

/// What native_layer_norm returns: the output and, per normalised row, the mean and
/// 1 / sqrt(var + eps), shaped like torch.native_layer_norm's ([..., 1, ..., 1]). The two
/// tensors are copies: changing them does not affect backward.
template <std::floating_point T>
struct LayerNormResult {
  Var<T> out;
  Tensor<T> mean;
  Tensor<T> rstd;
};

namespace ops::detail {

/// layer_norm's checks, and its rows as a grouped-norm view (one group per row).
template <std::floating_point T>
kernels::GroupedNormView layer_norm_view(const Var<T>& x, const Shape& normalized_shape, const Var<T>* weight,
                                         const Var<T>* bias, double eps) {
  const index_t d = ops::detail::check_trailing(x, normalized_shape, "layer_norm()");
  FEC_CHECK(eps >= 0, ValueError, "layer_norm(): eps must be >= 0, got ", eps);
  for (const Var<T>* p : {weight, bias})
    if (p)
      FEC_CHECK(p->shape() == normalized_shape, ShapeError, "layer_norm(): weight and bias must have shape ",
                to_string(normalized_shape), ", got ", to_string(p->shape()));
  const kernels::GroupedNormView v{.n = d > 0 ? x.numel() / d : 0, .groups = 1, .per_group = d, .inner = 1};
  return v;
}

}  // namespace ops::detail

/// torch.native_layer_norm: layer_norm that also returns the statistics it used.
template <std::floating_point T>
LayerNormResult<T> native_layer_norm(const Var<T>& x, const Shape& normalized_shape, ops::detail::VarPtr<T> weight = nullptr,
                                     ops::detail::VarPtr<T> bias = nullptr, double eps = 1e-5) {
  const kernels::GroupedNormView v = ops::detail::layer_norm_view(x, normalized_shape, weight, bias, eps);
  LayerNormResult<T> r;
  r.out = ops::detail::grouped_norm(x, weight, bias, v, eps, "layer_norm", &r.mean, &r.rstd);
  Shape stat_shape = x.shape();
  for (std::size_t i = stat_shape.size() - normalized_shape.size(); i < stat_shape.size(); ++i) stat_shape[i] = 1;
  r.mean = r.mean.reshape(stat_shape);
  r.rstd = r.rstd.reshape(stat_shape);
  return r;
}
template <std::floating_point T>
LayerNormResult<T> native_layer_norm(const Var<T>& x, const Shape& normalized_shape, const Var<T>& weight,
                                     const Var<T>& bias, double eps = 1e-5) {
  return native_layer_norm(x, normalized_shape, &weight, &bias, eps);
}

/// torch.nn.functional.layer_norm: normalises over the trailing dims `normalized_shape`;
/// weight and bias (optional) have that shape.
template <std::floating_point T>
Var<T> layer_norm(const Var<T>& x, const Shape& normalized_shape, ops::detail::VarPtr<T> weight = nullptr,
                  ops::detail::VarPtr<T> bias = nullptr, double eps = 1e-5) {
  const kernels::GroupedNormView v = ops::detail::layer_norm_view(x, normalized_shape, weight, bias, eps);
  return ops::detail::grouped_norm(x, weight, bias, v, eps, "layer_norm");
}
template <std::floating_point T>
Var<T> layer_norm(const Var<T>& x, const Shape& normalized_shape, const Var<T>& weight, const Var<T>& bias,
                  double eps = 1e-5) {
  return layer_norm(x, normalized_shape, &weight, &bias, eps);
}

/// torch.nn.functional.group_norm: x [N, C, *], statistics per sample and group of
/// C / num_groups channels; weight and bias (optional) are [C].
template <std::floating_point T>
Var<T> group_norm(const Var<T>& x, index_t num_groups, ops::detail::VarPtr<T> weight = nullptr,
                  ops::detail::VarPtr<T> bias = nullptr, double eps = 1e-5) {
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
  const kernels::GroupedNormView v{.n = n, .groups = num_groups, .per_group = c / num_groups, .inner = s};
  return ops::detail::grouped_norm(x, weight, bias, v, eps, "group_norm");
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
Var<T> batch_norm(const Var<T>& x, ops::detail::TensorPtr<T> running_mean, ops::detail::TensorPtr<T> running_var,
                  ops::detail::VarPtr<T> weight, ops::detail::VarPtr<T> bias, bool training, double momentum = 0.1,
                  double eps = 1e-5) {
  FEC_CHECK(x.dim() >= 2, ShapeError, "batch_norm(): expected input (N, C, *) of rank >= 2, got ",
            to_string(x.shape()));
  const index_t c = x.shape()[1];
  const kernels::BatchNormView v{
      .n = x.shape()[0], .c = c, .s = c > 0 && x.shape()[0] > 0 ? x.numel() / (x.shape()[0] * c) : 0};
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
  FEC_CHECK(eps >= 0 && momentum >= 0 && momentum <= 1, ValueError,
            "batch_norm(): need eps >= 0 and momentum in [0, 1], got eps ", eps, ", momentum ", momentum);

  Tensor<T> y = Tensor<T>::empty(x.shape());
  Tensor<T> mean = Tensor<T>::empty({c}), rstd = Tensor<T>::empty({c});
  const bool update = training && running_mean;
  kernels::batch_norm_forward(x.value().data(), weight ? weight->value().data() : nullptr,
                              bias ? bias->value().data() : nullptr, y.data(), mean.data(), rstd.data(),
                              running_mean ? running_mean->data() : nullptr,
                              running_var ? running_var->data() : nullptr, v, training, momentum, eps);
  if (update) {  // written in place above
    running_mean->mark_modified();
    running_var->mark_modified();
  }
  const ops::detail::NormInputs<T> in(x, weight, bias);
  return autograd::record(std::move(y), "batch_norm", in.list(),
                          [v, wi = in.wi, bi = in.bi, training, mean, rstd](autograd::Node<T>& n) {
    const bool need_x = n.input_needs_grad(0);
    const bool need_w = wi >= 0 && n.input_needs_grad(wi), need_b = bi >= 0 && n.input_needs_grad(bi);
    Tensor<T> dx, dw, db;
    if (need_x) dx = Tensor<T>::empty(n.grad.shape());
    if (need_w) dw = Tensor<T>::empty({v.c});
    if (need_b) db = Tensor<T>::empty({v.c});
    kernels::batch_norm_backward(n.grad.data(), n.input_value(0).data(), wi >= 0 ? n.input_value(wi).data() : nullptr,
                                 mean.data(), rstd.data(), need_x ? dx.data() : nullptr,
                                 need_w ? dw.data() : nullptr, need_b ? db.data() : nullptr, v, training);
    if (need_x) ops::detail::send(n, 0, std::move(dx));
    if (need_w) ops::detail::send(n, wi, std::move(dw));
    if (need_b) ops::detail::send(n, bi, std::move(db));
  });
}

/// torch.nn.functional.instance_norm: x [N, C, *]; each (sample, channel) is normalised over
/// its spatial elements (use_input_stats, the default), or with the running statistics
/// (use_input_stats = false: they must be given). With use_input_stats and running
/// statistics given, these move towards the batch means of the per-instance means and
/// unbiased variances with `momentum`. weight and bias are optional [C].
template <std::floating_point T>
Var<T> instance_norm(const Var<T>& x, ops::detail::TensorPtr<T> running_mean = nullptr,
                     ops::detail::TensorPtr<T> running_var = nullptr, ops::detail::VarPtr<T> weight = nullptr,
                     ops::detail::VarPtr<T> bias = nullptr, bool use_input_stats = true, double momentum = 0.1,
                     double eps = 1e-5) {
  constexpr const char* call = "instance_norm()";
  FEC_CHECK(x.dim() >= 2, ShapeError, call, ": expected input (N, C, *) of rank >= 2, got ", to_string(x.shape()));
  const index_t n = x.shape()[0], c = x.shape()[1];
  const index_t s = n > 0 && c > 0 ? x.numel() / (n * c) : 0;
  FEC_CHECK((running_mean == nullptr) == (running_var == nullptr), ValueError, call,
            ": give both running_mean and running_var or neither");
  FEC_CHECK(use_input_stats || running_mean, ValueError, call,
            ": use_input_stats = false needs running_mean and running_var");
  ops::detail::check_per_channel(running_mean, c, call, "running_mean", x.shape());
  ops::detail::check_per_channel(running_var, c, call, "running_var", x.shape());
  ops::detail::check_per_channel(weight, c, call, "weight", x.shape());
  ops::detail::check_per_channel(bias, c, call, "bias", x.shape());
  FEC_CHECK(eps >= 0 && momentum >= 0 && momentum <= 1, ValueError, call,
            ": need eps >= 0 and momentum in [0, 1], got eps ", eps, ", momentum ", momentum);
  if (!use_input_stats) return batch_norm(x, running_mean, running_var, weight, bias, false, momentum, eps);
  FEC_CHECK(s > 1, ValueError, call, ": expected more than 1 spatial element when using input statistics, got input ",
            to_string(x.shape()));
  const kernels::GroupedNormView v{.n = n, .groups = c, .per_group = 1, .inner = s};
  if (!running_mean) return ops::detail::grouped_norm(x, weight, bias, v, eps, "instance_norm");
  Tensor<T> mean;
  Var<T> y = ops::detail::grouped_norm(x, weight, bias, v, eps, "instance_norm", &mean);
  Tensor<T> var = Tensor<T>::empty({v.rows()});
  kernels::grouped_norm_row_unbiased_var(x.value().data(), mean.data(), var.data(), v);
  T* rm = running_mean->data();
  T* rv = running_var->data();
  for (index_t ch = 0; ch < c; ++ch) {
    double sm = 0, sv = 0;
    for (index_t i = 0; i < n; ++i) {
      sm += mean[i * c + ch];
      sv += var[i * c + ch];
    }
    rm[ch] = static_cast<T>((1 - momentum) * rm[ch] + momentum * sm / static_cast<double>(n));
    rv[ch] = static_cast<T>((1 - momentum) * rv[ch] + momentum * sv / static_cast<double>(n));
  }
  running_mean->mark_modified();
  running_var->mark_modified();
  return y;
}

/// torch.nn.functional.rms_norm (torch >= 2.4): y = x / sqrt(mean(x^2) + eps) * weight over
/// the trailing dims `normalized_shape`; weight (optional) has that shape; eps defaults to
/// std::numeric_limits<T>::epsilon() (torch.finfo(dtype).eps).
template <std::floating_point T>
Var<T> rms_norm(const Var<T>& x, const Shape& normalized_shape, ops::detail::VarPtr<T> weight = nullptr,
                std::optional<double> eps = std::nullopt) {
  const index_t d = ops::detail::check_trailing(x, normalized_shape, "rms_norm()");
  const double e = eps.value_or(static_cast<double>(std::numeric_limits<T>::epsilon()));
  FEC_CHECK(e >= 0, ValueError, "rms_norm(): eps must be >= 0, got ", e);
  if (weight)
    FEC_CHECK(weight->shape() == normalized_shape, ShapeError, "rms_norm(): weight must have shape ",
              to_string(normalized_shape), ", got ", to_string(weight->shape()));
  const index_t rows = d > 0 ? x.numel() / d : 0;
  Tensor<T> y = Tensor<T>::empty(x.shape());
  Tensor<T> rstd = Tensor<T>::empty({rows});
  kernels::rms_norm_forward(x.value().data(), weight ? weight->value().data() : nullptr, y.data(), rstd.data(), rows,
                            d, e);
  const ops::detail::NormInputs<T> in(x, weight, nullptr);
  return autograd::record(std::move(y), "rms_norm", in.list(), [rows, d, wi = in.wi, rstd](autograd::Node<T>& n) {
    const T* g = n.grad.data();
    const T* xv = n.input_value(0).data();
    const T* w = wi >= 0 ? n.input_value(wi).data() : nullptr;
    if (n.input_needs_grad(0)) {
      Tensor<T> dx = Tensor<T>::empty(n.grad.shape());
      kernels::rms_norm_backward_input(g, xv, w, rstd.data(), dx.data(), rows, d);
      ops::detail::send(n, 0, std::move(dx));
    }
    if (wi >= 0 && n.input_needs_grad(wi)) {
      Tensor<T> dw = Tensor<T>::empty(n.input_shape(wi));
      kernels::rms_norm_backward_weight(g, xv, rstd.data(), dw.data(), rows, d);
      ops::detail::send(n, wi, std::move(dw));
    }
  });
}
template <std::floating_point T>
Var<T> rms_norm(const Var<T>& x, const Shape& normalized_shape, const Var<T>& weight,
                std::optional<double> eps = std::nullopt) {
  return rms_norm(x, normalized_shape, &weight, eps);
}

}  // namespace fec
