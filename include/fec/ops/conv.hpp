// fec/ops/conv.hpp: differentiable convolutions with torch.nn.functional's semantics:
// conv1d / conv2d / conv3d (stride, zero padding, dilation, groups, optional bias) and
// conv_transpose1d / 2d / 3d (plus output_padding). Weights are laid out as in PyTorch:
// conv [C_out, C_in/groups, k...], transposed conv [C_in, C_out/groups, k...].
// Padding is a number per dimension, or torch's strings `Padding::same` (stride 1 only;
// total d*(k-1) split floor-left / ceil-right, so an odd total pads one more at the end)
// and `Padding::valid` (none); `TemporalPadding::causal` pads the first spatial
// dimension (T of NCTHW, L of NCL) by d*(k-1) at the front only (a causal video conv).
//
// Forward and backward lower to kernels/conv.hpp (vol2col + GEMM), whose padding is
// symmetric: an asymmetric padding ('same' with an odd total, causal) runs the symmetric
// part in the kernel and zero-pads the rest explicitly first (ops/pad.hpp), whose backward
// crops the gradient. A transposed convolution is the adjoint of the convolution that maps
// its output back to its input, so its forward is that convolution's backward-data, its
// input gradient that convolution's forward, and its weight gradient the convolution's
// weight gradient with the roles of input and output gradient swapped.
#pragma once

#include <optional>
#include <ostream>
#include <string>
#include <type_traits>

#include "fec/kernels/conv.hpp"
#include "fec/ops/detail.hpp"
#include "fec/ops/expanding_array.hpp"
#include "fec/ops/pad.hpp"

namespace fec {

/// torch's padding strings for convolutions: `.padding = fec::Padding::same`.
enum class Padding { same, valid };

/// How a convolution pads its first spatial dimension (T of (N,C,T,H,W), L of (N,C,L)):
/// as `padding` says, or causally: dilation * (kernel - 1) zeros at the front, none at the
/// back, so output frame t sees input frames <= t only.
enum class TemporalPadding { as_padding, causal };

/// A convolution's zero padding: one number for every spatial dimension (`.padding = 1`),
/// one per dimension (`.padding = {0, 1, 1}`), or Padding::same / Padding::valid. Reads as
/// the ExpandingArray of explicit amounts (zero for same / valid until resolved against the
/// kernel, see resolve_conv_padding).
template <std::size_t D>
class ConvPadding : public ExpandingArray<D> {
 public:
  ConvPadding() : ExpandingArray<D>(0) {}
  ConvPadding(index_t v) : ExpandingArray<D>(v) {}  // NOLINT: `.padding = 1`
  ConvPadding(std::initializer_list<index_t> list) : ExpandingArray<D>(list) {}
  ConvPadding(const std::array<index_t, D>& values) : ExpandingArray<D>(values) {}  // NOLINT
  ConvPadding(const ExpandingArray<D>& values) : ExpandingArray<D>(values) {}       // NOLINT
  ConvPadding(Padding mode) : ExpandingArray<D>(0), mode_(mode) {}                  // NOLINT: `.padding = Padding::same`

  bool is_same() const { return mode_ == Padding::same; }
  bool is_valid() const { return mode_ == Padding::valid; }
  /// Explicit amounts (not a string).
  bool is_explicit() const { return !mode_; }
  bool operator==(const ConvPadding&) const = default;

  /// "(1, 1)", "'same'" or "'valid'".
  std::string to_string() const {
    return is_same() ? "'same'" : is_valid() ? "'valid'" : ExpandingArray<D>::to_string();
  }

 private:
  std::optional<Padding> mode_;
};

template <std::size_t D>
std::ostream& operator<<(std::ostream& os, const ConvPadding<D>& p) {
  return os << p.to_string();
}

/// torch.nn.functional.conv{1,2,3}d's keyword arguments (zero padding), plus causal
/// temporal padding.
template <std::size_t D>
struct ConvFuncOptions {
  ExpandingArray<D> stride = 1;
  ConvPadding<D> padding = 0;
  ExpandingArray<D> dilation = 1;
  index_t groups = 1;
  TemporalPadding temporal_padding = TemporalPadding::as_padding;
};
using Conv1dFuncOptions = ConvFuncOptions<1>;
using Conv2dFuncOptions = ConvFuncOptions<2>;
using Conv3dFuncOptions = ConvFuncOptions<3>;

/// torch.nn.functional.conv_transpose{1,2,3}d's keyword arguments.
template <std::size_t D>
struct ConvTransposeFuncOptions {
  ExpandingArray<D> stride = 1;
  ExpandingArray<D> padding = 0;
  ExpandingArray<D> output_padding = 0;
  ExpandingArray<D> dilation = 1;
  index_t groups = 1;
};
using ConvTranspose1dFuncOptions = ConvTransposeFuncOptions<1>;
using ConvTranspose2dFuncOptions = ConvTransposeFuncOptions<2>;
using ConvTranspose3dFuncOptions = ConvTransposeFuncOptions<3>;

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
kernels::ConvGeometry conv_geometry(const Shape& x, const Shape& w, const ConvFuncOptions<D>& p, const char* call) {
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

/// Checks what torch checks of a convolution's padding choice before any shape is known:
/// 'same' needs stride 1; causal temporal padding needs a temporal dimension (Conv1d's L or
/// Conv3d's T) and replaces padding[0], which must then be 0 (or 'same' / 'valid').
template <std::size_t D>
void check_conv_padding(const char* call, const ExpandingArray<D>& stride, const ConvPadding<D>& padding,
                        TemporalPadding temporal) {
  if (padding.is_same())
    for (std::size_t i = 0; i < D; ++i)
      FEC_CHECK(stride[i] == 1, ValueError, call, ": padding='same' needs stride 1 (as torch), got stride ", stride);
  if (temporal == TemporalPadding::causal) {
    FEC_CHECK(D != 2, ValueError, call,
              ": causal temporal padding pads the time dimension of (N,C,L) or (N,C,T,H,W) inputs; "
              "a 2-D convolution has none");
    FEC_CHECK(!padding.is_explicit() || padding[0] == 0, ValueError, call,
              ": causal temporal padding replaces the temporal padding, so padding[0] must be 0, got padding ",
              padding);
  }
}

/// Zero padding of a convolution with kernel sizes `kernel`, before (front) and after
/// (back) the input along each spatial dimension.
template <std::size_t D>
struct ConvPadAmounts {
  std::array<index_t, D> front{}, back{};
};

template <std::size_t D>
ConvPadAmounts<D> resolve_conv_padding(const char* call, const ConvFuncOptions<D>& p, const std::array<index_t, D>& kernel) {
  check_conv_padding<D>(call, p.stride, p.padding, p.temporal_padding);
  ConvPadAmounts<D> a;
  for (std::size_t i = 0; i < D; ++i) {
    if (p.padding.is_same()) {  // torch: total d(k-1), the odd one at the end
      const index_t total = p.dilation[i] * (kernel[i] - 1);
      a.front[i] = total / 2;
      a.back[i] = total - total / 2;
    } else {
      a.front[i] = a.back[i] = p.padding[i];  // 0 for 'valid'
    }
  }
  if (p.temporal_padding == TemporalPadding::causal) {
    a.front[0] = p.dilation[0] * (kernel[0] - 1);
    a.back[0] = 0;
  }
  return a;
}

template <std::size_t D, std::floating_point T>
Var<T> conv_nd(const Var<T>& x, const Var<T>& w, const Var<T>* bias, const ConvFuncOptions<D>& p, const char* call,
               const kernels::PackedLhsCache* weight_cache = nullptr);

/// conv_nd with padding 'same' / 'valid' or causal: the symmetric part of the padding goes
/// to the kernel, the rest is an explicit zero pad of the input first.
template <std::size_t D, std::floating_point T>
Var<T> conv_nd_resolved(const Var<T>& x, const Var<T>& w, const Var<T>* bias, const ConvFuncOptions<D>& p,
                        const char* call, const kernels::PackedLhsCache* weight_cache) {
  check_conv_ranks<D>(call, x.shape(), w.shape(), p.groups, "[C_out, C_in/groups, kernel...]");
  check_window_params<D>(call, p.stride, p.padding, p.dilation);
  // The channel checks of conv_geometry, before the padding copy changes the input's shape.
  FEC_CHECK(w.shape()[0] % p.groups == 0, ValueError, call, ": groups=", p.groups, " does not divide the weight's ",
            w.shape()[0], " output channels (weight ", to_string(w.shape()), ")");
  FEC_CHECK(x.shape()[1] == w.shape()[1] * p.groups, ShapeError, call, ": input ", to_string(x.shape()), " has ",
            x.shape()[1], " channels, weight ", to_string(w.shape()), " with groups=", p.groups, " expects ",
            w.shape()[1] * p.groups);
  std::array<index_t, D> kernel{};
  for (std::size_t i = 0; i < D; ++i) kernel[i] = w.shape()[2 + i];
  const ConvPadAmounts<D> a = resolve_conv_padding<D>(call, p, kernel);
  ConvFuncOptions<D> q = p;
  q.temporal_padding = TemporalPadding::as_padding;
  std::array<index_t, D> sym{};
  std::array<index_t, 2 * D> extra{};  // torch order: last dimension first
  bool asymmetric = false;
  for (std::size_t i = 0; i < D; ++i) {
    sym[i] = std::min(a.front[i], a.back[i]);
    extra[2 * (D - 1 - i)] = a.front[i] - sym[i];
    extra[2 * (D - 1 - i) + 1] = a.back[i] - sym[i];
    asymmetric = asymmetric || a.front[i] != a.back[i];
  }
  q.padding = ExpandingArray<D>(sym);
  if (!asymmetric) return conv_nd<D>(x, w, bias, q, call, weight_cache);
  const Var<T> padded = pad_op(x, std::span<const index_t>(extra), PadMode::constant, std::nullopt, call);
  return conv_nd<D>(padded, w, bias, q, call, weight_cache);
}

/// `weight_cache` (a module's): keeps the packed weights across calls while they do not change.
/// It is used only where no gradient reaches w (inference, a frozen module): a weight being
/// trained changes every step, and its packed copy would be memory spent for one use.
template <std::size_t D, std::floating_point T>
Var<T> conv_nd(const Var<T>& x, const Var<T>& w, const Var<T>* bias, const ConvFuncOptions<D>& p, const char* call,
               const kernels::PackedLhsCache* weight_cache) {
  if (!p.padding.is_explicit() || p.temporal_padding != TemporalPadding::as_padding)
    return conv_nd_resolved<D>(x, w, bias, p, call, weight_cache);
  const kernels::ConvGeometry g = conv_geometry<D>(x.shape(), w.shape(), p, call);
  check_bias(call, bias, g.out_channels);
  Tensor<T> y = Tensor<T>::empty(conv_output_shape<D>(g, g.out_channels, false));
  const bool cache = weight_cache && !(autograd::is_grad_enabled() && w.requires_grad());
  kernels::conv_forward(g, x.value().data(), w.value().data(), bias ? bias->value().data() : nullptr, y.data(),
                        cache ? weight_cache : nullptr, w.value().version());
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
kernels::ConvGeometry conv_transpose_geometry(const Shape& x, const Shape& w, const ConvTransposeFuncOptions<D>& p,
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
Var<T> conv_transpose_nd(const Var<T>& x, const Var<T>& w, const Var<T>* bias, const ConvTransposeFuncOptions<D>& p,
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
              std::type_identity_t<const Var<T>*> bias = nullptr, const Conv1dFuncOptions& p = {}) {
  return ops::detail::conv_nd<1>(x, weight, bias, p, "conv1d()");
}
template <std::floating_point T>
Var<T> conv1d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight, const std::type_identity_t<Var<T>>& bias,
              const Conv1dFuncOptions& p = {}) {
  return ops::detail::conv_nd<1>(x, weight, &bias, p, "conv1d()");
}

/// torch.nn.functional.conv2d: x (N,C_in,H,W), weight [C_out, C_in/groups, kh, kw], bias [C_out] or null.
template <std::floating_point T>
Var<T> conv2d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight,
              std::type_identity_t<const Var<T>*> bias = nullptr, const Conv2dFuncOptions& p = {}) {
  return ops::detail::conv_nd<2>(x, weight, bias, p, "conv2d()");
}
template <std::floating_point T>
Var<T> conv2d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight, const std::type_identity_t<Var<T>>& bias,
              const Conv2dFuncOptions& p = {}) {
  return ops::detail::conv_nd<2>(x, weight, &bias, p, "conv2d()");
}

/// torch.nn.functional.conv3d: x (N,C_in,D,H,W), weight [C_out, C_in/groups, kd, kh, kw], bias [C_out] or null.
template <std::floating_point T>
Var<T> conv3d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight,
              std::type_identity_t<const Var<T>*> bias = nullptr, const Conv3dFuncOptions& p = {}) {
  return ops::detail::conv_nd<3>(x, weight, bias, p, "conv3d()");
}
template <std::floating_point T>
Var<T> conv3d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight, const std::type_identity_t<Var<T>>& bias,
              const Conv3dFuncOptions& p = {}) {
  return ops::detail::conv_nd<3>(x, weight, &bias, p, "conv3d()");
}

/// torch.nn.functional.conv_transpose1d: x (N,C_in,L), weight [C_in, C_out/groups, k],
/// bias [C_out] or null; output length (L-1)*stride - 2*padding + dilation*(k-1) + output_padding + 1.
template <std::floating_point T>
Var<T> conv_transpose1d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight,
                        std::type_identity_t<const Var<T>*> bias = nullptr, const ConvTranspose1dFuncOptions& p = {}) {
  return ops::detail::conv_transpose_nd<1>(x, weight, bias, p, "conv_transpose1d()");
}
template <std::floating_point T>
Var<T> conv_transpose1d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight,
                        const std::type_identity_t<Var<T>>& bias, const ConvTranspose1dFuncOptions& p = {}) {
  return ops::detail::conv_transpose_nd<1>(x, weight, &bias, p, "conv_transpose1d()");
}

/// torch.nn.functional.conv_transpose2d: x (N,C_in,H,W), weight [C_in, C_out/groups, kh, kw],
/// bias [C_out] or null; output size (in-1)*stride - 2*padding + dilation*(k-1) + output_padding + 1.
template <std::floating_point T>
Var<T> conv_transpose2d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight,
                        std::type_identity_t<const Var<T>*> bias = nullptr, const ConvTranspose2dFuncOptions& p = {}) {
  return ops::detail::conv_transpose_nd<2>(x, weight, bias, p, "conv_transpose2d()");
}
template <std::floating_point T>
Var<T> conv_transpose2d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight,
                        const std::type_identity_t<Var<T>>& bias, const ConvTranspose2dFuncOptions& p = {}) {
  return ops::detail::conv_transpose_nd<2>(x, weight, &bias, p, "conv_transpose2d()");
}

/// torch.nn.functional.conv_transpose3d: x (N,C_in,D,H,W), weight [C_in, C_out/groups, kd, kh, kw],
/// bias [C_out] or null; output sizes as conv_transpose2d's, per dimension.
template <std::floating_point T>
Var<T> conv_transpose3d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight,
                        std::type_identity_t<const Var<T>*> bias = nullptr, const ConvTranspose3dFuncOptions& p = {}) {
  return ops::detail::conv_transpose_nd<3>(x, weight, bias, p, "conv_transpose3d()");
}
template <std::floating_point T>
Var<T> conv_transpose3d(const Var<T>& x, const std::type_identity_t<Var<T>>& weight,
                        const std::type_identity_t<Var<T>>& bias, const ConvTranspose3dFuncOptions& p = {}) {
  return ops::detail::conv_transpose_nd<3>(x, weight, &bias, p, "conv_transpose3d()");
}

}  // namespace fec
