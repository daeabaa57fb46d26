// fec/nn/pooling.hpp: the pooling modules, stateless wrappers around ops/pooling.hpp with
// torch.nn's names and defaults: MaxPool2d, AvgPool2d (stride = kernel unless given,
// count_include_pad = true), AdaptiveAvgPool1d / 2d / 3d (PyTorch's uneven-bin rule; the
// 1-D one is FEC's temporal binning of T frame embeddings into B bins, paper Sec. III-B).
#pragma once

#include <algorithm>

#include "fec/nn/module.hpp"
#include "fec/ops/pooling.hpp"

namespace fec::nn {

/// torch.nn.MaxPool2d: `nn::MaxPool2d<float> pool({.kernel = 3, .stride = 2, .padding = 1});`
namespace detail {

/// Validates pooling options when a module is built (shapes come at forward): the window
/// geometry on a plane just large enough for the dilated kernel.
inline void check_pool_options(const char* name, const ExpandingArray<2>& kernel, const ExpandingArray<2>& stride,
                               const ExpandingArray<2>& padding, const ExpandingArray<2>& dilation, bool ceil_mode) {
  const index_t h = (kernel.is_set() ? kernel[0] : 1) * std::max<index_t>(dilation[0], 1);
  const index_t w = (kernel.is_set() ? kernel[1] : 1) * std::max<index_t>(dilation[1], 1);
  ops::detail::pool_geometry<2>({1, 1, h, w}, kernel, stride, padding, dilation, ceil_mode, name);
}

}  // namespace detail

/// torch.nn.MaxPool2d: `nn::MaxPool2d<float> pool({.kernel = 3, .stride = 2, .padding = 1});`
template <std::floating_point T = float>
class MaxPool2d : public Module {
 public:
  using Options = MaxPool2dParams;

  MaxPool2d() = default;
  explicit MaxPool2d(const Options& opt) : options_(opt) {
    detail::check_pool_options("MaxPool2d", opt.kernel, opt.stride, opt.padding, opt.dilation, opt.ceil_mode);
  }

  /// x (N,C,H,W) -> (N,C,H',W')
  Var<T> forward(const Var<T>& x) const { return ops::detail::max_pool2d_op(x, options_, "MaxPool2d::forward()"); }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }
  void visit(Visitor<T>&) {}
  const Options& options() const { return options_; }

 private:
  Options options_;
};

/// torch.nn.AvgPool2d: `nn::AvgPool2d<float> pool({.kernel = 2});`
template <std::floating_point T = float>
class AvgPool2d : public Module {
 public:
  using Options = AvgPool2dParams;

  AvgPool2d() = default;
  explicit AvgPool2d(const Options& opt) : options_(opt) {
    detail::check_pool_options("AvgPool2d", opt.kernel, opt.stride, opt.padding, ExpandingArray<2>(1), opt.ceil_mode);
    FEC_CHECK(!opt.divisor_override || *opt.divisor_override != 0, ValueError,
              "AvgPool2d: divisor_override must be non-zero");
  }

  /// x (N,C,H,W) -> (N,C,H',W')
  Var<T> forward(const Var<T>& x) const { return ops::detail::avg_pool2d_op(x, options_, "AvgPool2d::forward()"); }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }
  void visit(Visitor<T>&) {}
  const Options& options() const { return options_; }

 private:
  Options options_;
};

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
