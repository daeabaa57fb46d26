// fec/ops/conv.hpp: differentiable convolutions with torch.nn.functional's semantics:
// conv1d / conv2d / conv3d (stride, zero padding, dilation, groups, optional bias) and
// conv_transpose2d (plus output_padding). Weights are laid out as in PyTorch:
// conv [C_out, C_in/groups, k...], transposed conv [C_in, C_out/groups, k...].
//
// Forward and backward lower to kernels/conv.hpp (vol2col + GEMM). A transposed
// convolution is the adjoint of the convolution that maps its output back to its input,
// so its forward is that convolution's backward-data, its input gradient that
// convolution's forward, and its weight gradient the convolution's weight gradient with
// the roles of input and output gradient swapped.
#pragma once

#include <type_traits>

#include "fec/kernels/conv.hpp"
#include "fec/ops/detail.hpp"
#include "fec/ops/expanding_array.hpp"

namespace fec {

/// torch.nn.functional.conv{1,2,3}d's keyword arguments (padding is zero padding).
template <std::size_t D>
struct ConvParams {
  ExpandingArray<D> stride = 1;
  ExpandingArray<D> padding = 0;
  ExpandingArray<D> dilation = 1;
  index_t groups = 1;
};
using Conv1dParams = ConvParams<1>;
using Conv2dParams = ConvParams<2>;
using Conv3dParams = ConvParams<3>;

/// torch.nn.functional.conv_transpose{1,2,3}d's keyword arguments.
template <std::size_t D>
struct ConvTransposeParams {
  ExpandingArray<D> stride = 1;
  ExpandingArray<D> padding = 0;
  ExpandingArray<D> output_padding = 0;
  ExpandingArray<D> dilation = 1;
  index_t groups = 1;
};
using ConvTranspose2dParams = ConvTransposeParams<2>;

namespace ops::detail {

/// "(N,C,L)", "(N,C,H,W)" or "(N,C,D,H,W)" for D spatial dimensions.
inline const char* spatial_layout(std::size_t d) {
  return d == 1 ? "(N,C,L)" : d == 2 ? "(N,C,H,W)" : "(N,C,D,H,W)";
}

/// Spatial sizes of a shape's trailing D dimensions, as "(8, 8)".
template <std::size_t D>
std::string spatial_string(const Shape& s) {
  std::array<index_t, D> a{};
  for (std::size_t i = 0; i < D; ++i) a[i] = s[s.size() - D + i];
  return ExpandingArray<D>(a).to_string();
}

template <std::size_t D>
void check_window_params(const char* call, const ExpandingArray<D>& stride, const ExpandingArray<D>& padding,
                         const ExpandingArray<D>& dilation) {
  for (std::size_t i = 0; i < D; ++i) {
    FEC_CHECK(stride[i] >= 1, ValueError, call, ": stride must be >= 1, got ", stride);
    FEC_CHECK(padding[i] >= 0, ValueError, call, ": padding must be >= 0, got ", padding);
    FEC_CHECK(dilation[i] >= 1, ValueError, call, ": dilation must be >= 1, got ", dilation);
  }
}

/// torch's rule for transposed convolutions: 0 <= output_padding < max(stride, dilation).
template <std::size_t D>
void check_output_padding(const char* call, const ExpandingArray<D>& output_padding, const ExpandingArray<D>& stride,
                          const ExpandingArray<D>& dilation) {
  for (std::size_t i = 0; i < D; ++i)
    FEC_CHECK(output_padding[i] >= 0 && output_padding[i] < std::max(stride[i], dilation[i]), ValueError, call,
              ": output_padding must be >= 0 and smaller than stride or dilation, got output_padding ", output_padding,
              " with stride ", stride, " and dilation ", dilation);
}

/// Checks rank D+2 of the input (x) and weight (w) and groups; `w_layout` describes the weight.
template <std::size_t D>
void check_conv_ranks(const char* call, const Shape& x, const Shape& w, index_t groups, const char* w_layout) {
  constexpr index_t rank = static_cast<index_t>(D) + 2;
  FEC_CHECK(static_cast<index_t>(x.size()) == rank, ShapeError, call, ": expected rank-", rank, " input ",
            spatial_layout(D), ", got ", to_string(x));
  FEC_CHECK(static_cast<index_t>(w.size()) == rank, ShapeError, call, ": expected a rank-", rank, " weight ",
            w_layout, ", got ", to_string(w));
  FEC_CHECK(groups >= 1, ValueError, call, ": groups must be >= 1, got ", groups);
  for (std::size_t i = 2; i < w.size(); ++i)
    FEC_CHECK(w[i] >= 1, ShapeError, call, ": weight ", to_string(w), " has an empty kernel");
}

/// Right-aligns D spatial sizes into kernels' (depth, height, width).
template <std::size_t D>
std::array<index_t, 3> to3(const std::array<index_t, D>& a, index_t fill) {
  std::array<index_t, 3> out{fill, fill, fill};
  for (std::size_t i = 0; i < D; ++i) out[3 - D + i] = a[i];
  return out;
}
template <std::size_t D>
std::array<index_t, 3> spatial3(const Shape& s) {
  std::array<index_t, D> a{};
  for (std::size_t i = 0; i < D; ++i) a[i] = s[2 + i];
  return to3<D>(a, 1);
}

template <std::floating_point T>
void check_bias(const char* call, const Var<T>* bias, index_t channels) {
  if (bias)
    FEC_CHECK(bias->dim() == 1 && bias->shape()[0] == channels, ShapeError, call, ": bias must be [", channels,
              "], got ", to_string(bias->shape()));
}

/// The geometry of conv{D}d(x, w) with `p`, validated; `call` names the caller in errors.
template <std::size_t D>
kernels::ConvGeometry conv_geometry(const Shape& x, const Shape& w, const ConvParams<D>& p, const char* call) {
  check_conv_ranks<D>(call, x, w, p.groups, "[C_out, C_in/groups, kernel...]");
  check_window_params<D>(call, p.stride, p.padding, p.dilation);
  FEC_CHECK(w[0] % p.groups == 0, ValueError, call, ": groups=", p.groups, " does not divide the weight's ", w[0],
            " output channels (weight ", to_string(w), ")");
  FEC_CHECK(x[1] == w[1] * p.groups, ShapeError, call, ": input ", to_string(x), " has ", x[1],
            " channels, weight ", to_string(w), " with groups=", p.groups, " expects ", w[1] * p.groups);
  kernels::ConvGeometry g;
  g.batch = x[0];
  g.in_channels = x[1];
  g.out_channels = w[0];
  g.groups = p.groups;
  g.in = spatial3<D>(x);
  g.kernel = spatial3<D>(w);
  g.stride = to3<D>(p.stride.values(), 1);
  g.padding = to3<D>(p.padding.values(), 0);
  g.dilation = to3<D>(p.dilation.values(), 1);
  for (int d = 0; d < 3; ++d) {
    g.out[d] = kernels::conv_output_size(g.in[d], g.kernel[d], g.stride[d], g.padding[d], g.dilation[d]);
    FEC_CHECK(g.out[d] >= 1, ShapeError, call, ": kernel ", spatial_string<D>(w), " with dilation ", p.dilation,
              " is larger than the padded input ", spatial_string<D>(x), " + 2 * padding ", p.padding, " (input ",
              to_string(x), ")");
  }
  return g;
}

template <std::size_t D>
Shape conv_output_shape(const kernels::ConvGeometry& g, index_t channels, bool of_input) {
  Shape s{g.batch, channels};
  const auto& sp = of_input ? g.in : g.out;
  for (std::size_t i = 0; i < D; ++i) s.push_back(sp[3 - D + i]);
  return s;
}

template <std::size_t D, std::floating_point T>
Var<T> conv_nd(const Var<T>& x, const Var<T>& w, const Var<T>* bias, const ConvParams<D>& p, const char* call) {
  const kernels::ConvGeometry g = conv_geometry<D>(x.shape(), w.shape(), p, call);
  check_bias(call, bias, g.out_channels);
  Tensor<T> y = Tensor<T>::empty(conv_output_shape<D>(g, g.out_channels, false));
  kernels::conv_forward(g, x.value().data(), w.value().data(), bias ? bias->value().data() : nullptr, y.data());
  auto rule = [g](autograd::Node<T>& n) {
    const bool need_x = n.input_needs_grad(0), need_w = n.input_needs_grad(1);
    Tensor<T> dx = need_x ? Tensor<T>::empty(n.input_shape(0)) : Tensor<T>();
    Tensor<T> dw = need_w ? Tensor<T>::empty(n.input_shape(1)) : Tensor<T>();
    kernels::conv_backward(g, n.input_value(0).data(), n.input_value(1).data(), n.grad.data(),
                           need_x ? dx.data() : nullptr, need_w ? dw.data() : nullptr);
    if (need_x) send(n, 0, std::move(dx));
    if (need_w) send(n, 1, std::move(dw));
    if (n.num_inputs() > 2 && n.input_needs_grad(2)) {
      Tensor<T> db = Tensor<T>::empty({g.out_channels});
      kernels::channel_sum(g.batch, g.out_channels, g.out_plane(), n.grad.data(), db.data());
      send(n, 2, std::move(db));
    }
  };
  if (bias) return autograd::record(std::move(y), "conv", {&x, &w, bias}, rule);
  return autograd::record(std::move(y), "conv", {&x, &w}, rule);
}

/// The geometry of the convolution whose adjoint is conv_transpose{D}d(x, w) with `p`:
/// its input is the transposed convolution's output and its output that one's input.
template <std::size_t D>
kernels::ConvGeometry conv_transpose_geometry(const Shape& x, const Shape& w, const ConvTransposeParams<D>& p,
                                              const char* call) {
  check_conv_ranks<D>(call, x, w, p.groups, "[C_in, C_out/groups, kernel...]");
  check_window_params<D>(call, p.stride, p.padding, p.dilation);
  check_output_padding<D>(call, p.output_padding, p.stride, p.dilation);
  FEC_CHECK(x[1] == w[0], ShapeError, call, ": input ", to_string(x), " has ", x[1], " channels, weight ",
            to_string(w), " expects ", w[0]);
  FEC_CHECK(w[0] % p.groups == 0, ValueError, call, ": groups=", p.groups, " does not divide the weight's ", w[0],
            " input channels (weight ", to_string(w), ")");
  kernels::ConvGeometry g;
  g.batch = x[0];
  g.in_channels = w[1] * p.groups;
  g.out_channels = w[0];
  g.groups = p.groups;
  g.out = spatial3<D>(x);
  g.kernel = spatial3<D>(w);
  g.stride = to3<D>(p.stride.values(), 1);
  g.padding = to3<D>(p.padding.values(), 0);
  g.dilation = to3<D>(p.dilation.values(), 1);
  const auto op = to3<D>(p.output_padding.values(), 0);
  for (int d = 0; d < 3; ++d) {
    g.in[d] = (g.out[d] - 1) * g.stride[d] - 2 * g.padding[d] + g.dilation[d] * (g.kernel[d] - 1) + op[d] + 1;
    FEC_CHECK(g.in[d] >= 1, ShapeError, call, ": input ", to_string(x), " with kernel ", spatial_string<D>(w),
              ", stride ", p.stride, ", padding ", p.padding, " gives an empty output");
  }
  return g;
}

template <std::size_t D, std::floating_point T>
Var<T> conv_transpose_nd(const Var<T>& x, const Var<T>& w, const Var<T>* bias, const ConvTransposeParams<D>& p,
                         const char* call) {
  const kernels::ConvGeometry g = conv_transpose_geometry<D>(x.shape(), w.shape(), p, call);
  check_bias(call, bias, g.in_channels);
  Tensor<T> y = Tensor<T>::empty(conv_output_shape<D>(g, g.in_channels, true));
  kernels::conv_backward<T>(g, nullptr, w.value().data(), x.value().data(), y.data(), nullptr);
  if (bias) kernels::add_channel_bias(g.batch, g.in_channels, g.in_plane(), bias->value().data(), y.data());
  auto rule = [g](autograd::Node<T>& n) {
    if (n.input_needs_grad(0)) {
      Tensor<T> dx = Tensor<T>::empty(n.input_shape(0));
      kernels::conv_forward<T>(g, n.grad.data(), n.input_value(1).data(), nullptr, dx.data());
      send(n, 0, std::move(dx));
    }
    if (n.input_needs_grad(1)) {
      Tensor<T> dw = Tensor<T>::empty(n.input_shape(1));
      kernels::conv_backward<T>(g, n.grad.data(), n.input_value(1).data(), n.input_value(0).data(), nullptr,
                                dw.data());
      send(n, 1, std::move(dw));
    }
    if (n.num_inputs() > 2 && n.input_needs_grad(2)) {
      Tensor<T> db = Tensor<T>::empty({g.in_channels});
      kernels::channel_sum(g.batch, g.in_channels, g.in_plane(), n.grad.data(), db.data());
      send(n, 2, std::move(db));
    }
  };
  if (bias) return autograd::record(std::move(y), "conv_transpose", {&x, &w, bias}, rule);
  return autograd::record(std::move(y), "conv_transpose", {&x, &w}, rule);
}

}  // namespace ops::detail

/// torch.nn.functional.conv1d: x (N,C_in,L), weight [C_out, C_in/groups, k], bias [C_out] or null.
template <std::floating_point T>
Var<T> conv1d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight,
              std::type_identity_t<const Var<T>*> bias = nullptr, const Conv1dParams& p = {}) {
  return ops::detail::conv_nd<1>(x, weight, bias, p, "conv1d()");
}
template <std::floating_point T>
Var<T> conv1d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight, const std::type_identity_t<Var<T>>& bias,
              const Conv1dParams& p = {}) {
  return ops::detail::conv_nd<1>(x, weight, &bias, p, "conv1d()");
}

/// torch.nn.functional.conv2d: x (N,C_in,H,W), weight [C_out, C_in/groups, kh, kw], bias [C_out] or null.
template <std::floating_point T>
Var<T> conv2d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight,
              std::type_identity_t<const Var<T>*> bias = nullptr, const Conv2dParams& p = {}) {
  return ops::detail::conv_nd<2>(x, weight, bias, p, "conv2d()");
}
template <std::floating_point T>
Var<T> conv2d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight, const std::type_identity_t<Var<T>>& bias,
              const Conv2dParams& p = {}) {
  return ops::detail::conv_nd<2>(x, weight, &bias, p, "conv2d()");
}

/// torch.nn.functional.conv3d: x (N,C_in,D,H,W), weight [C_out, C_in/groups, kd, kh, kw], bias [C_out] or null.
template <std::floating_point T>
Var<T> conv3d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight,
              std::type_identity_t<const Var<T>*> bias = nullptr, const Conv3dParams& p = {}) {
  return ops::detail::conv_nd<3>(x, weight, bias, p, "conv3d()");
}
template <std::floating_point T>
Var<T> conv3d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight, const std::type_identity_t<Var<T>>& bias,
              const Conv3dParams& p = {}) {
  return ops::detail::conv_nd<3>(x, weight, &bias, p, "conv3d()");
}

/// torch.nn.functional.conv_transpose2d: x (N,C_in,H,W), weight [C_in, C_out/groups, kh, kw],
/// bias [C_out] or null; output size (in-1)*stride - 2*padding + dilation*(k-1) + output_padding + 1.
template <std::floating_point T>
Var<T> conv_transpose2d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight,
                        std::type_identity_t<const Var<T>*> bias = nullptr, const ConvTranspose2dParams& p = {}) {
  return ops::detail::conv_transpose_nd<2>(x, weight, bias, p, "conv_transpose2d()");
}
template <std::floating_point T>
Var<T> conv_transpose2d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight,
                        const std::type_identity_t<Var<T>>& bias, const ConvTranspose2dParams& p = {}) {
  return ops::detail::conv_transpose_nd<2>(x, weight, &bias, p, "conv_transpose2d()");
}

}  // namespace fec
