// fec/nn/pooling.hpp: the pooling modules, stateless wrappers around ops/pooling.hpp with
// torch.nn's names and defaults: MaxPool1d / 2d / 3d (forward_with_indices() is torch's
// return_indices=True), AvgPool1d / 2d / 3d (stride = kernel unless given,
// count_include_pad = true), AdaptiveAvgPool1d / 2d / 3d (PyTorch's uneven-bin rule; the
// 1-D one is FEC's temporal binning of T frame embeddings into B bins, paper Sec. III-B).
#pragma once

#include <algorithm>

#include "fec/nn/module.hpp"
#include "fec/ops/pooling.hpp"

namespace fec::nn {

namespace detail {

/// Validates pooling options when a module is built (shapes come at forward): the window
/// geometry on a volume just large enough for the dilated kernel.
template <std::size_t D>
void check_pool_options(const char* name, const ExpandingArray<D>& kernel, const ExpandingArray<D>& stride,
                        const ExpandingArray<D>& padding, const ExpandingArray<D>& dilation, bool ceil_mode) {
  Shape probe{1, 1};
  for (std::size_t i = 0; i < D; ++i) probe.push_back((kernel.is_set() ? kernel[i] : 1) * std::max<index_t>(dilation[i], 1));
  ops::detail::pool_geometry<D>(probe, kernel, stride, padding, dilation, ceil_mode, name);
}

template <std::size_t D>
constexpr const char* pool_name(bool max, bool forward) {
  if (max) {
    if (forward) return D == 1 ? "MaxPool1d::forward()" : D == 2 ? "MaxPool2d::forward()" : "MaxPool3d::forward()";
    return D == 1 ? "MaxPool1d" : D == 2 ? "MaxPool2d" : "MaxPool3d";
  }
  if (forward) return D == 1 ? "AvgPool1d::forward()" : D == 2 ? "AvgPool2d::forward()" : "AvgPool3d::forward()";
  return D == 1 ? "AvgPool1d" : D == 2 ? "AvgPool2d" : "AvgPool3d";
}

}  // namespace detail

/// torch.nn.MaxPool{1,2,3}d: `nn::MaxPool2d<float> pool({.kernel = 3, .stride = 2, .padding = 1});`
template <std::size_t D, std::floating_point T = float>
class MaxPoolNd : public Module {
 public:
  using Options = MaxPoolFuncOptions<D>;

  MaxPoolNd() = default;
  explicit MaxPoolNd(const Options& opt) : options_(opt) {
    detail::check_pool_options<D>(detail::pool_name<D>(true, false), opt.kernel, opt.stride, opt.padding, opt.dilation,
                                  opt.ceil_mode);
  }

  /// x (N,C,spatial...) -> (N,C,spatial'...)
  Var<T> forward(const Var<T>& x) const {
    return ops::detail::max_pool_op<D>(x, options_, detail::pool_name<D>(true, true));
  }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }
  /// torch's return_indices=True: the output and each maximum's flat index in its plane.
  MaxPoolWithIndices<T> forward_with_indices(const Var<T>& x) const {
    return ops::detail::max_pool_with_indices_op<D>(x, options_, detail::pool_name<D>(true, true));
  }
  void visit(Visitor<T>&) {}
  const Options& options() const { return options_; }

 private:
  Options options_;
};

template <std::floating_point T = float>
using MaxPool1d = MaxPoolNd<1, T>;
template <std::floating_point T = float>
using MaxPool2d = MaxPoolNd<2, T>;
template <std::floating_point T = float>
using MaxPool3d = MaxPoolNd<3, T>;

/// torch.nn.AvgPool{1,2,3}d: `nn::AvgPool2d<float> pool({.kernel = 2});`
template <std::size_t D, std::floating_point T = float>
class AvgPoolNd : public Module {
 public:
  using Options = AvgPoolFuncOptions<D>;

  AvgPoolNd() = default;
  explicit AvgPoolNd(const Options& opt) : options_(opt) {
    detail::check_pool_options<D>(detail::pool_name<D>(false, false), opt.kernel, opt.stride, opt.padding,
                                  ExpandingArray<D>(1), opt.ceil_mode);
    FEC_CHECK(!opt.divisor_override || *opt.divisor_override != 0, ValueError, detail::pool_name<D>(false, false),
              ": divisor_override must be non-zero");
  }

  /// x (N,C,spatial...) -> (N,C,spatial'...)
  Var<T> forward(const Var<T>& x) const {
    return ops::detail::avg_pool_op<D>(x, options_, detail::pool_name<D>(false, true));
  }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }
  void visit(Visitor<T>&) {}
  const Options& options() const { return options_; }

 private:
  Options options_;
};

template <std::floating_point T = float>
using AvgPool1d = AvgPoolNd<1, T>;
template <std::floating_point T = float>
using AvgPool2d = AvgPoolNd<2, T>;
template <std::floating_point T = float>
using AvgPool3d = AvgPoolNd<3, T>;

/// Options of AdaptiveAvgPool{D}d: the number of bins per spatial dimension.
template <std::size_t D>
struct AdaptiveAvgPoolOptions {
  ExpandingArray<D> output_size{};
};

/// torch.nn.AdaptiveAvgPool{1,2,3}d; use the aliases below.
template <std::size_t D, std::floating_point T = float>
class AdaptiveAvgPoolNd : public Module {
 public:
  using Options = AdaptiveAvgPoolOptions<D>;

  AdaptiveAvgPoolNd() = default;
  explicit AdaptiveAvgPoolNd(const Options& opt) : options_(opt) {
    FEC_CHECK(opt.output_size.is_set(), ValueError, name(), ": output size must be given");
    for (std::size_t i = 0; i < D; ++i)
      FEC_CHECK(opt.output_size[i] >= 1, ValueError, name(), ": output size must be >= 1, got ", opt.output_size);
  }

  /// x (N,C,spatial...) -> (N,C,output_size...)
  Var<T> forward(const Var<T>& x) const {
    return ops::detail::adaptive_avg_pool<D>(x, options_.output_size, forward_name());
  }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }
  void visit(Visitor<T>&) {}
  const Options& options() const { return options_; }

 private:
  static constexpr const char* name() {
    return D == 1 ? "AdaptiveAvgPool1d" : D == 2 ? "AdaptiveAvgPool2d" : "AdaptiveAvgPool3d";
  }
  static constexpr const char* forward_name() {
    return D == 1 ? "AdaptiveAvgPool1d::forward()" : D == 2 ? "AdaptiveAvgPool2d::forward()" : "AdaptiveAvgPool3d::forward()";
  }
  Options options_;
};

template <std::floating_point T = float>
using AdaptiveAvgPool1d = AdaptiveAvgPoolNd<1, T>;
template <std::floating_point T = float>
using AdaptiveAvgPool2d = AdaptiveAvgPoolNd<2, T>;
template <std::floating_point T = float>
using AdaptiveAvgPool3d = AdaptiveAvgPoolNd<3, T>;

}  // namespace fec::nn
