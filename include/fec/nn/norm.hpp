// fec/nn/norm.hpp: normalisation layers with torch.nn's definitions, defaults and state-dict
// names: BatchNorm1d/2d/3d, GroupNorm, LayerNorm, InstanceNorm1d/2d/3d and RMSNorm. Each
// module calls its functional form in ops/norm.hpp (batch_norm, group_norm, layer_norm,
// instance_norm, rms_norm), whose kernels are in kernels/norm.hpp.
//
// BatchNorm takes its statistics per channel over (N, spatial) and, in training, updates
// the running estimates (momentum m = 0.1; with momentum = nullopt the cumulative average
// m = 1 / batches). InstanceNorm normalises each (sample, channel) over its spatial
// elements; like torch it has no affine parameters and no running statistics by default.
#pragma once

#include <optional>
#include <utility>
#include <vector>

#include "fec/nn/module.hpp"
#include "fec/ops/norm.hpp"
#include "fec/ops/shape.hpp"

namespace fec {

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

  /// Training mode with running statistics updates them; otherwise this is the const forward.
  Var<T> forward(const Var<T>& x) {
    if (!(is_training() && options_.track_running_stats)) return std::as_const(*this).forward(x);
    check_input(x);
    const double factor = options_.momentum.value_or(1.0 / (double(num_batches_tracked_.value()[0]) + 1));
    Var<T> y = batch_norm(x, &running_mean_.mutable_value(), &running_var_.mutable_value(), weight_ptr(), bias_ptr(),
                          true, factor, options_.eps);
    num_batches_tracked_.mutable_value()[0] += T(1);
    return y;
  }
  /// Evaluation mode (the running statistics, only read) or no running statistics (batch
  /// statistics): reads the module and writes nothing, so several threads may run it on one
  /// module at once. Training mode with running statistics needs the non-const forward.
  Var<T> forward(const Var<T>& x) const {
    FEC_CHECK(!(is_training() && options_.track_running_stats), ValueError, name(),
              "::forward(): in training mode the forward updates the running statistics, which a const module "
              "cannot; call it on a non-const module, or eval() first");
    check_input(x);
    const bool track = options_.track_running_stats;
    // batch_norm(training = false) only reads the running statistics: no write, no version bump.
    Tensor<T>* rm = track ? const_cast<Tensor<T>*>(&running_mean_.value()) : nullptr;
    Tensor<T>* rv = track ? const_cast<Tensor<T>*>(&running_var_.value()) : nullptr;
    return batch_norm(x, rm, rv, weight_ptr(), bias_ptr(), !track, 0.0, options_.eps);
  }
  Var<T> operator()(const Var<T>& x) { return forward(x); }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }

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
  void check_input(const Var<T>& x) const {
    if constexpr (SpatialDims == 1)
      FEC_CHECK(x.dim() == 2 || x.dim() == 3, ShapeError,
                "BatchNorm1d::forward(): expected rank-2 (N,C) or rank-3 (N,C,L) input, got ", to_string(x.shape()));
    else
      FEC_CHECK(x.dim() == SpatialDims + 2, ShapeError, name(), "::forward(): expected rank-", SpatialDims + 2,
                " input ", SpatialDims == 2 ? "(N,C,H,W)" : "(N,C,D,H,W)", ", got ", to_string(x.shape()));
    FEC_CHECK(x.shape()[1] == options_.num_features, ShapeError, name(), "::forward(): expected ",
              options_.num_features, " channels (dim 1), got input ", to_string(x.shape()));
  }
  const Var<T>* weight_ptr() const { return weight_.defined() ? &weight_.var() : nullptr; }
  const Var<T>* bias_ptr() const { return bias_.defined() ? &bias_.var() : nullptr; }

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

struct InstanceNormOptions {
  index_t num_features = 0;
  double eps = 1e-5;
  double momentum = 0.1;
  bool affine = false;               // torch's default (unlike BatchNorm)
  bool track_running_stats = false;  // torch's default (unlike BatchNorm)
};

/// torch.nn.InstanceNorm{1,2,3}d on batched (N, C, *) or unbatched (C, *) input. State
/// names: weight (ones) and bias (zeros) when affine; running_mean (zeros), running_var
/// (ones) and num_batches_tracked (0; torch never advances it for instance norm) when
/// track_running_stats. Training mode, or track_running_stats = false, normalises with the
/// instance statistics (and with track_running_stats updates the running ones); evaluation
/// with track_running_stats uses the running statistics.
template <std::floating_point T, int SpatialDims>
class InstanceNormNd : public Module {
 public:
  using Options = InstanceNormOptions;

  InstanceNormNd() = default;
  explicit InstanceNormNd(const Options& opt) : options_(opt) {
    FEC_CHECK(opt.num_features > 0, ValueError, name(), ": num_features must be positive, got ", opt.num_features);
    FEC_CHECK(opt.eps >= 0, ValueError, name(), ": eps must be >= 0, got ", opt.eps);
    FEC_CHECK(opt.momentum >= 0 && opt.momentum <= 1, ValueError, name(), ": momentum must be in [0, 1], got ",
              opt.momentum);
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
    FEC_CHECK(x.dim() == SpatialDims + 1 || x.dim() == SpatialDims + 2, ShapeError, name(),
              "::forward(): expected rank-", SpatialDims + 1, " (C, ", spatial(), ") or rank-", SpatialDims + 2,
              " (N, C, ", spatial(), ") input, got ", to_string(x.shape()));
    const bool batched = x.dim() == SpatialDims + 2;
    const index_t c = x.shape()[batched ? 1 : 0];
    // Without affine parameters or running statistics num_features is not used (torch 1.13
    // accepts any channel count then); with them the channels must match.
    FEC_CHECK(c == options_.num_features || !(options_.affine || options_.track_running_stats), ShapeError, name(),
              "::forward(): expected ", options_.num_features, " channels, got input ", to_string(x.shape()));
    const bool track = options_.track_running_stats;
    const bool use_input_stats = is_training() || !track;
    Tensor<T>* rm = track ? &running_mean_.mutable_value() : nullptr;
    Tensor<T>* rv = track ? &running_var_.mutable_value() : nullptr;
    const Var<T> xb = batched ? x : unsqueeze(x, 0);
    Var<T> y = instance_norm(xb, rm, rv, weight_.defined() ? &weight_.var() : nullptr,
                             bias_.defined() ? &bias_.var() : nullptr, use_input_stats, options_.momentum,
                             options_.eps);
    return batched ? y : squeeze(y, 0);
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
    return SpatialDims == 1 ? "InstanceNorm1d" : SpatialDims == 2 ? "InstanceNorm2d" : "InstanceNorm3d";
  }
  static constexpr const char* spatial() { return SpatialDims == 1 ? "L" : SpatialDims == 2 ? "H, W" : "D, H, W"; }
  Options options_;
  Parameter<T> weight_, bias_;
  Buffer<T> running_mean_, running_var_, num_batches_tracked_;
};

template <std::floating_point T = float>
using InstanceNorm1d = InstanceNormNd<T, 1>;
template <std::floating_point T = float>
using InstanceNorm2d = InstanceNormNd<T, 2>;
template <std::floating_point T = float>
using InstanceNorm3d = InstanceNormNd<T, 3>;

struct RMSNormOptions {
  Shape normalized_shape;
  std::optional<double> eps = std::nullopt;  // machine epsilon of T, as torch's None
  bool elementwise_affine = true;
};

/// torch.nn.RMSNorm (torch >= 2.4) over the trailing dims normalized_shape; weight (ones)
/// of that shape when elementwise_affine.
template <std::floating_point T = float>
class RMSNorm : public Module {
 public:
  using Options = RMSNormOptions;

  RMSNorm() = default;
  explicit RMSNorm(const Options& opt) : options_(opt) {
    FEC_CHECK(!opt.normalized_shape.empty(), ValueError, "RMSNorm: normalized_shape must have at least one dim");
    for (index_t d : opt.normalized_shape)
      FEC_CHECK(d > 0, ValueError, "RMSNorm: normalized_shape sizes must be positive, got ",
                to_string(opt.normalized_shape));
    FEC_CHECK(!opt.eps || *opt.eps >= 0, ValueError, "RMSNorm: eps must be >= 0, got ", opt.eps.value_or(0));
    if (opt.elementwise_affine) weight_ = Parameter<T>(Tensor<T>::ones(opt.normalized_shape));
  }
  /// RMSNorm over the last dim of size `features`.
  explicit RMSNorm(index_t features) : RMSNorm(Options{.normalized_shape = {features}}) {}

  Var<T> forward(const Var<T>& x) const {
    return rms_norm(x, options_.normalized_shape, weight_.defined() ? &weight_.var() : nullptr, options_.eps);
  }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }

  void visit(Visitor<T>& v) { v.parameter("weight", weight_); }

  const Options& options() const { return options_; }
  Parameter<T>& weight() { return weight_; }
  const Parameter<T>& weight() const { return weight_; }

 private:
  Options options_;
  Parameter<T> weight_;
};

}  // namespace nn

}  // namespace fec
