// fec/nn/conv.hpp: nn::Conv1d, Conv2d, Conv3d (torch.nn.Conv*d: weight
// [out, in/groups, k...], bias [out]) and nn::ConvTranspose1d, 2d, 3d (weight
// [in, out/groups, k...]), zero padding: amounts, Padding::same / Padding::valid as torch's
// strings, and `.temporal_padding = TemporalPadding::causal` for Conv1d / Conv3d (a causal
// video conv: d*(k_t-1) frames of zeros at the front of T, none at the back).
// Default initialisation as PyTorch's reset_parameters():
// weight kaiming_uniform_(a = sqrt(5)) = U(-1/sqrt(fan_in), 1/sqrt(fan_in)) and bias
// U(-1/sqrt(fan_in), 1/sqrt(fan_in)), fan_in = weight.size(1) * prod(kernel).
// The modules call the functional forms of ops/conv.hpp.
#pragma once

#include <cmath>

#include "fec/nn/init.hpp"
#include "fec/nn/module.hpp"
#include "fec/ops/conv.hpp"

namespace fec::nn {

/// Options of Conv{D}d, in torch's order.
template <std::size_t D>
struct ConvOptions {
  index_t in = 0;
  index_t out = 0;
  ExpandingArray<D> kernel{};
  ExpandingArray<D> stride = 1;
  ConvPadding<D> padding = 0;
  ExpandingArray<D> dilation = 1;
  index_t groups = 1;
  bool bias = true;
  /// fec's addition: causal padding of T (Conv3d) or L (Conv1d).
  TemporalPadding temporal_padding = TemporalPadding::as_padding;
};

/// Options of ConvTranspose{D}d, in torch's order.
template <std::size_t D>
struct ConvTransposeOptions {
  index_t in = 0;
  index_t out = 0;
  ExpandingArray<D> kernel{};
  ExpandingArray<D> stride = 1;
  ExpandingArray<D> padding = 0;
  ExpandingArray<D> output_padding = 0;
  index_t groups = 1;
  bool bias = true;
  ExpandingArray<D> dilation = 1;
};

namespace detail {

template <std::size_t D>
constexpr const char* conv_name(bool transposed) {
  if (transposed) return D == 1 ? "ConvTranspose1d" : D == 2 ? "ConvTranspose2d" : "ConvTranspose3d";
  return D == 1 ? "Conv1d" : D == 2 ? "Conv2d" : "Conv3d";
}
template <std::size_t D>
constexpr const char* conv_forward_name(bool transposed) {
  if (transposed)
    return D == 1 ? "ConvTranspose1d::forward()" : D == 2 ? "ConvTranspose2d::forward()" : "ConvTranspose3d::forward()";
  return D == 1 ? "Conv1d::forward()" : D == 2 ? "Conv2d::forward()" : "Conv3d::forward()";
}

/// Checks the options shared by convolutions and returns the weight shape
/// [w0, w1/groups, kernel...]; w0 = out and w1 = in for a convolution, swapped for a
/// transposed one.
template <std::size_t D>
Shape conv_weight_shape(const char* name, index_t in, index_t out, const ExpandingArray<D>& kernel, index_t groups,
                        bool transposed) {
  FEC_CHECK(in > 0 && out > 0, ValueError, name, ": in and out must be positive, got in=", in, " out=", out);
  FEC_CHECK(kernel.is_set(), ValueError, name, ": kernel size must be given");
  for (std::size_t i = 0; i < D; ++i)
    FEC_CHECK(kernel[i] >= 1, ValueError, name, ": kernel size must be >= 1, got ", kernel);
  FEC_CHECK(groups >= 1 && in % groups == 0 && out % groups == 0, ValueError, name, ": groups=", groups,
            " must be >= 1 and divide in=", in, " and out=", out);
  Shape w = transposed ? Shape{in, out / groups} : Shape{out, in / groups};
  for (std::size_t i = 0; i < D; ++i) w.push_back(kernel[i]);
  return w;
}

/// torch's reset_parameters() for convolutions: weight and bias U(+-1/sqrt(fan_in)).
template <std::floating_point T>
void conv_default_init(Parameter<T>& weight, Parameter<T>& bias, const Shape& wshape, index_t bias_size, bool has_bias,
                       Generator& gen) {
  Tensor<T> w = Tensor<T>::empty(wshape);
  init::kaiming_uniform_(w, gen, std::sqrt(5.0));
  weight = Parameter<T>(std::move(w));
  if (has_bias) {
    const double bound = 1.0 / std::sqrt(static_cast<double>(init::fan_in_and_fan_out(weight.value()).first));
    Tensor<T> b = Tensor<T>::empty({bias_size});
    init::uniform_(b, gen, -bound, bound);
    bias = Parameter<T>(std::move(b));
  }
}

}  // namespace detail

/// Convolution over D spatial dimensions; use the aliases Conv1d, Conv2d, Conv3d.
template <std::size_t D, std::floating_point T = float>
class ConvNd : public Module {
 public:
  using Options = ConvOptions<D>;

  ConvNd() = default;
  /// PyTorch's default initialisation from `gen`.
  ConvNd(const Options& opt, Generator& gen) : options_(opt) {
    const char* name = detail::conv_name<D>(false);
    const Shape w = detail::conv_weight_shape<D>(name, opt.in, opt.out, opt.kernel, opt.groups, false);
    ops::detail::check_window_params<D>(name, opt.stride, opt.padding, opt.dilation);
    ops::detail::check_conv_padding<D>(name, opt.stride, opt.padding, opt.temporal_padding);
    detail::conv_default_init(weight_, bias_, w, opt.out, opt.bias, gen);
  }

  /// x (N, in, spatial...) -> (N, out, spatial'...)
  /// Where no gradient reaches the weight (NoGradGuard, a frozen module), the weights packed
  /// for the GEMM are kept across calls until they change (kernels::PackedLhsCache); same bits.
  Var<T> forward(const Var<T>& x) const {
    return ops::detail::conv_nd<D>(x, weight_.var(), bias_.defined() ? &bias_.var() : nullptr, params(),
                                   detail::conv_forward_name<D>(false), &packed_weight_);
  }
  /// Bytes of the packed weights this module keeps (0 until an inference call packs them).
  std::size_t packed_weight_bytes() const { return packed_weight_.bytes(); }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }

  void visit(Visitor<T>& v) {
    v.parameter("weight", weight_);
    v.parameter("bias", bias_);
  }

  /// The functional arguments this module passes to conv{D}d().
  ConvFuncOptions<D> params() const {
    return {options_.stride, options_.padding, options_.dilation, options_.groups, options_.temporal_padding};
  }
  const Options& options() const { return options_; }
  Parameter<T>& weight() { return weight_; }
  Parameter<T>& bias() { return bias_; }
  const Parameter<T>& weight() const { return weight_; }
  const Parameter<T>& bias() const { return bias_; }

 private:
  Options options_;
  Parameter<T> weight_;
  Parameter<T> bias_;
  kernels::PackedLhsCache packed_weight_;  // mutable inside: forward() is const and may run on several threads
};

template <std::floating_point T = float>
using Conv1d = ConvNd<1, T>;
template <std::floating_point T = float>
using Conv2d = ConvNd<2, T>;
template <std::floating_point T = float>
using Conv3d = ConvNd<3, T>;

/// Transposed convolution over D spatial dimensions (torch.nn.ConvTranspose{1,2,3}d); use
/// the aliases ConvTranspose1d, ConvTranspose2d, ConvTranspose3d.
template <std::size_t D, std::floating_point T = float>
class ConvTransposeNd : public Module {
 public:
  using Options = ConvTransposeOptions<D>;

  ConvTransposeNd() = default;
  /// PyTorch's default initialisation from `gen`.
  ConvTransposeNd(const Options& opt, Generator& gen) : options_(opt) {
    const char* name = detail::conv_name<D>(true);
    const Shape w = detail::conv_weight_shape<D>(name, opt.in, opt.out, opt.kernel, opt.groups, true);
    ops::detail::check_window_params<D>(name, opt.stride, opt.padding, opt.dilation);
    ops::detail::check_output_padding<D>(name, opt.output_padding, opt.stride, opt.dilation);
    detail::conv_default_init(weight_, bias_, w, opt.out, opt.bias, gen);
  }

  /// x (N, in, spatial...) -> (N, out, (in-1)*stride - 2*padding + dilation*(k-1) + output_padding + 1, ...)
  Var<T> forward(const Var<T>& x) const {
    return ops::detail::conv_transpose_nd<D>(x, weight_.var(), bias_.defined() ? &bias_.var() : nullptr, params(),
                                             detail::conv_forward_name<D>(true));
  }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }

  void visit(Visitor<T>& v) {
    v.parameter("weight", weight_);
    v.parameter("bias", bias_);
  }

  /// The functional arguments this module passes to conv_transpose{D}d().
  ConvTransposeFuncOptions<D> params() const {
    return {options_.stride, options_.padding, options_.output_padding, options_.dilation, options_.groups};
  }
  const Options& options() const { return options_; }
  Parameter<T>& weight() { return weight_; }
  Parameter<T>& bias() { return bias_; }
  const Parameter<T>& weight() const { return weight_; }
  const Parameter<T>& bias() const { return bias_; }

 private:
  Options options_;
  Parameter<T> weight_;
  Parameter<T> bias_;
};

template <std::floating_point T = float>
using ConvTranspose1d = ConvTransposeNd<1, T>;
template <std::floating_point T = float>
using ConvTranspose2d = ConvTransposeNd<2, T>;
template <std::floating_point T = float>
using ConvTranspose3d = ConvTransposeNd<3, T>;

}  // namespace fec::nn
