// fec/ops/pooling.hpp: differentiable pooling with torch.nn.functional's semantics:
// max_pool1d / 2d / 3d (kernel, stride = kernel by default, padding, dilation, ceil_mode;
// the *_with_indices forms also return torch's return_indices=True indices: the flat
// index of each maximum within its (N, C) plane), avg_pool1d / 2d / 3d
// (count_include_pad = true by default, divisor_override) and adaptive_avg_pool1d / 2d / 3d
// (bin i of B over L covers [floor(iL/B), ceil((i+1)L/B)), so an uneven L/B works;
// adaptive_avg_pool1d over time is FEC's temporal binning, paper Sec. III-B). Kernels in
// kernels/pool.hpp, generic over 1-3 spatial dimensions.
#pragma once

#include <memory>
#include <optional>
#include <vector>

#include "fec/kernels/pool.hpp"
#include "fec/ops/conv.hpp"
#include "fec/ops/detail.hpp"
#include "fec/ops/expanding_array.hpp"

namespace fec {

/// torch.nn.functional.max_pool{1,2,3}d's arguments; an unset stride means stride = kernel.
template <std::size_t D>
struct MaxPoolFuncOptions {
  ExpandingArray<D> kernel{};
  ExpandingArray<D> stride{};
  ExpandingArray<D> padding = 0;
  ExpandingArray<D> dilation = 1;
  bool ceil_mode = false;
};
using MaxPool1dFuncOptions = MaxPoolFuncOptions<1>;
using MaxPool2dFuncOptions = MaxPoolFuncOptions<2>;
using MaxPool3dFuncOptions = MaxPoolFuncOptions<3>;

/// torch.nn.functional.avg_pool{1,2,3}d's arguments; an unset stride means stride = kernel.
/// (torch's avg_pool1d has no divisor_override; here every dimension count has it.)
template <std::size_t D>
struct AvgPoolFuncOptions {
  ExpandingArray<D> kernel{};
  ExpandingArray<D> stride{};
  ExpandingArray<D> padding = 0;
  bool ceil_mode = false;
  bool count_include_pad = true;
  std::optional<index_t> divisor_override{};
};
using AvgPool1dFuncOptions = AvgPoolFuncOptions<1>;
using AvgPool2dFuncOptions = AvgPoolFuncOptions<2>;
using AvgPool3dFuncOptions = AvgPoolFuncOptions<3>;

/// A max pooling's output and, per output element (same row-major layout), the flat index
/// of its maximum within the input's (N, C) plane: torch's return_indices=True
/// (h * W + w for 2-D, (d * H + h) * W + w for 3-D).
template <std::floating_point T>
struct MaxPoolWithIndices {
  Var<T> output;
  std::vector<index_t> indices;
};

namespace ops::detail {

/// Validated geometry of a D-dim pooling window over x (N, C, spatial...).
template <std::size_t D>
kernels::PoolGeometry pool_geometry(const Shape& x, const ExpandingArray<D>& kernel, const ExpandingArray<D>& stride_opt,
                                    const ExpandingArray<D>& padding, const ExpandingArray<D>& dilation, bool ceil_mode,
                                    const char* call) {
  constexpr index_t rank = static_cast<index_t>(D) + 2;
  FEC_CHECK(static_cast<index_t>(x.size()) == rank, ShapeError, call, ": expected rank-", rank, " input ",
            spatial_layout(D), ", got ", to_string(x));
  FEC_CHECK(kernel.is_set(), ValueError, call, ": kernel size must be given");
  const ExpandingArray<D> stride = stride_opt.value_or(kernel);
  for (std::size_t i = 0; i < D; ++i)
    FEC_CHECK(kernel[i] >= 1, ValueError, call, ": kernel size must be >= 1, got ", kernel);
  check_window_params<D>(call, stride, padding, dilation);
  for (std::size_t i = 0; i < D; ++i)
    FEC_CHECK(padding[i] <= kernel[i] / 2, ValueError, call, ": padding ", padding,
              " must be at most half the kernel size ", kernel);
  kernels::PoolGeometry g;
  g.planes = x[0] * x[1];
  g.in = spatial3<D>(x);
  g.kernel = to3<D>(kernel.values(), 1);
  g.stride = to3<D>(stride.values(), 1);
  g.padding = to3<D>(padding.values(), 0);
  g.dilation = to3<D>(dilation.values(), 1);
  for (int d = 0; d < 3; ++d) {
    g.out[d] = kernels::pool_output_size(g.in[d], g.kernel[d], g.stride[d], g.padding[d], g.dilation[d], ceil_mode);
    FEC_CHECK(g.out[d] >= 1, ShapeError, call, ": kernel ", kernel, " with dilation ", dilation,
              " is larger than the padded input ", spatial_string<D>(x), " + 2 * padding ", padding, " (input ",
              to_string(x), ")");
  }
  return g;
}

/// [N, C] + the geometry's D output sizes.
template <std::size_t D>
Shape pool_output_shape(const Shape& x, const kernels::PoolGeometry& g) {
  Shape s{x[0], x[1]};
  for (std::size_t i = 0; i < D; ++i) s.push_back(g.out[3 - D + i]);
  return s;
}

/// max_pool{D}d; `indices`, when given, receives the argmax of every output.
template <std::size_t D, std::floating_point T>
Var<T> max_pool_op(const Var<T>& x, const MaxPoolFuncOptions<D>& p, const char* call, std::vector<index_t>* indices = nullptr) {
  const kernels::PoolGeometry g = pool_geometry<D>(x.shape(), p.kernel, p.stride, p.padding, p.dilation, p.ceil_mode, call);
  Tensor<T> y = Tensor<T>::empty(pool_output_shape<D>(x.shape(), g));
  if (!indices && !(autograd::is_grad_enabled() && x.requires_grad())) {  // nothing will read the argmax
    kernels::max_pool_forward<T>(g, x.value().data(), y.data(), nullptr);
    return Var<T>(std::move(y));
  }
  auto argmax = std::make_shared<std::vector<index_t>>(static_cast<std::size_t>(y.numel()));
  kernels::max_pool_forward(g, x.value().data(), y.data(), argmax->data());
  if (indices) *indices = *argmax;
  return autograd::record(std::move(y), D == 1 ? "max_pool1d" : D == 2 ? "max_pool2d" : "max_pool3d", {&x}, [g, argmax](autograd::Node<T>& n) {
    Tensor<T> dx = Tensor<T>::empty(n.input_shape(0));
    kernels::max_pool_backward(g, n.grad.data(), argmax->data(), dx.data());
    send(n, 0, std::move(dx));
  });
}

template <std::size_t D, std::floating_point T>
Var<T> avg_pool_op(const Var<T>& x, const AvgPoolFuncOptions<D>& p, const char* call) {
  const kernels::PoolGeometry g = pool_geometry<D>(x.shape(), p.kernel, p.stride, p.padding, ExpandingArray<D>(1),
                                                   p.ceil_mode, call);
  if (p.divisor_override)
    FEC_CHECK(*p.divisor_override != 0, ValueError, call, ": divisor_override must be non-zero");
  const kernels::AvgPoolMode mode{p.count_include_pad, p.divisor_override};
  Tensor<T> y = Tensor<T>::empty(pool_output_shape<D>(x.shape(), g));
  kernels::avg_pool_forward(g, mode, x.value().data(), y.data());
  return autograd::record(std::move(y), D == 1 ? "avg_pool1d" : D == 2 ? "avg_pool2d" : "avg_pool3d", {&x}, [g, mode](autograd::Node<T>& n) {
    Tensor<T> dx = Tensor<T>::empty(n.input_shape(0));
    kernels::avg_pool_backward(g, mode, n.grad.data(), dx.data());
    send(n, 0, std::move(dx));
  });
}

template <std::size_t D, std::floating_point T>
MaxPoolWithIndices<T> max_pool_with_indices_op(const Var<T>& x, const MaxPoolFuncOptions<D>& p, const char* call) {
  MaxPoolWithIndices<T> r;
  r.output = max_pool_op<D>(x, p, call, &r.indices);
  return r;
}

template <std::size_t D, std::floating_point T>
Var<T> adaptive_avg_pool(const Var<T>& x, const ExpandingArray<D>& output_size, const char* call) {
  constexpr index_t rank = static_cast<index_t>(D) + 2;
  FEC_CHECK(x.dim() == rank, ShapeError, call, ": expected rank-", rank, " input ", spatial_layout(D), ", got ",
            to_string(x.shape()));
  FEC_CHECK(output_size.is_set(), ValueError, call, ": output size must be given");
  for (std::size_t i = 0; i < D; ++i) {
    FEC_CHECK(output_size[i] >= 1, ValueError, call, ": output size must be >= 1, got ", output_size);
    FEC_CHECK(x.shape()[2 + i] >= 1, ShapeError, call, ": input ", to_string(x.shape()),
              " has an empty spatial dimension");
  }
  kernels::PoolGeometry g;
  g.planes = x.shape()[0] * x.shape()[1];
  g.in = spatial3<D>(x.shape());
  g.out = to3<D>(output_size.values(), 1);
  Tensor<T> y = Tensor<T>::empty(pool_output_shape<D>(x.shape(), g));
  kernels::adaptive_avg_pool_forward(g, x.value().data(), y.data());
  return autograd::record(std::move(y), "adaptive_avg_pool", {&x}, [g](autograd::Node<T>& n) {
    Tensor<T> dx = Tensor<T>::empty(n.input_shape(0));
    kernels::adaptive_avg_pool_backward(g, n.grad.data(), dx.data());
    send(n, 0, std::move(dx));
  });
}

}  // namespace ops::detail

/// torch.nn.functional.max_pool1d on x (N,C,L).
template <std::floating_point T>
Var<T> max_pool1d(const Var<T>& x, const MaxPool1dFuncOptions& p) {
  return ops::detail::max_pool_op<1>(x, p, "max_pool1d()");
}
/// torch.nn.functional.max_pool2d on x (N,C,H,W).
template <std::floating_point T>
Var<T> max_pool2d(const Var<T>& x, const MaxPool2dFuncOptions& p) {
  return ops::detail::max_pool_op<2>(x, p, "max_pool2d()");
}
/// torch.nn.functional.max_pool3d on x (N,C,D,H,W).
template <std::floating_point T>
Var<T> max_pool3d(const Var<T>& x, const MaxPool3dFuncOptions& p) {
  return ops::detail::max_pool_op<3>(x, p, "max_pool3d()");
}

/// max_pool1d with return_indices=True: the output and each maximum's index in its plane.
template <std::floating_point T>
MaxPoolWithIndices<T> max_pool1d_with_indices(const Var<T>& x, const MaxPool1dFuncOptions& p) {
  return ops::detail::max_pool_with_indices_op<1>(x, p, "max_pool1d_with_indices()");
}
/// max_pool2d with return_indices=True: the output and each maximum's flat index h * W + w.
template <std::floating_point T>
MaxPoolWithIndices<T> max_pool2d_with_indices(const Var<T>& x, const MaxPool2dFuncOptions& p) {
  return ops::detail::max_pool_with_indices_op<2>(x, p, "max_pool2d_with_indices()");
}
/// max_pool3d with return_indices=True: the output and each maximum's flat index (d * H + h) * W + w.
template <std::floating_point T>
MaxPoolWithIndices<T> max_pool3d_with_indices(const Var<T>& x, const MaxPool3dFuncOptions& p) {
  return ops::detail::max_pool_with_indices_op<3>(x, p, "max_pool3d_with_indices()");
}

/// torch.nn.functional.avg_pool1d on x (N,C,L).
template <std::floating_point T>
Var<T> avg_pool1d(const Var<T>& x, const AvgPool1dFuncOptions& p) {
  return ops::detail::avg_pool_op<1>(x, p, "avg_pool1d()");
}
/// torch.nn.functional.avg_pool2d on x (N,C,H,W).
template <std::floating_point T>
Var<T> avg_pool2d(const Var<T>& x, const AvgPool2dFuncOptions& p) {
  return ops::detail::avg_pool_op<2>(x, p, "avg_pool2d()");
}
/// torch.nn.functional.avg_pool3d on x (N,C,D,H,W).
template <std::floating_point T>
Var<T> avg_pool3d(const Var<T>& x, const AvgPool3dFuncOptions& p) {
  return ops::detail::avg_pool_op<3>(x, p, "avg_pool3d()");
}

/// torch.nn.functional.adaptive_avg_pool1d: x (N,C,L) -> (N,C,output_size).
template <std::floating_point T>
Var<T> adaptive_avg_pool1d(const Var<T>& x, index_t output_size) {
  return ops::detail::adaptive_avg_pool<1>(x, ExpandingArray<1>(output_size), "adaptive_avg_pool1d()");
}
/// torch.nn.functional.adaptive_avg_pool2d: x (N,C,H,W) -> (N,C,oh,ow).
template <std::floating_point T>
Var<T> adaptive_avg_pool2d(const Var<T>& x, const ExpandingArray<2>& output_size) {
  return ops::detail::adaptive_avg_pool<2>(x, output_size, "adaptive_avg_pool2d()");
}
/// torch.nn.functional.adaptive_avg_pool3d: x (N,C,D,H,W) -> (N,C,od,oh,ow).
template <std::floating_point T>
Var<T> adaptive_avg_pool3d(const Var<T>& x, const ExpandingArray<3>& output_size) {
  return ops::detail::adaptive_avg_pool<3>(x, output_size, "adaptive_avg_pool3d()");
}

}  // namespace fec
