// fec/ops/pooling.hpp: differentiable pooling with torch.nn.functional's semantics:
// max_pool2d (kernel, stride = kernel by default, padding, dilation, ceil_mode),
// avg_pool2d (count_include_pad = true by default, divisor_override) and
// adaptive_avg_pool1d / 2d / 3d (bin i of B over L covers [floor(iL/B), ceil((i+1)L/B)),
// so an uneven L/B works; adaptive_avg_pool1d over time is FEC's temporal binning,
// paper Sec. III-B). Kernels in kernels/pool.hpp.
#pragma once

#include <memory>
#include <optional>
#include <vector>

#include "fec/kernels/pool.hpp"
#include "fec/ops/conv.hpp"
#include "fec/ops/detail.hpp"
#include "fec/ops/expanding_array.hpp"

namespace fec {

/// torch.nn.functional.max_pool2d's arguments; an unset stride means stride = kernel.
struct MaxPool2dParams {
  ExpandingArray<2> kernel{};
  ExpandingArray<2> stride{};
  ExpandingArray<2> padding = 0;
  ExpandingArray<2> dilation = 1;
  bool ceil_mode = false;
};

/// torch.nn.functional.avg_pool2d's arguments; an unset stride means stride = kernel.
struct AvgPool2dParams {
  ExpandingArray<2> kernel{};
  ExpandingArray<2> stride{};
  ExpandingArray<2> padding = 0;
  bool ceil_mode = false;
  bool count_include_pad = true;
  std::optional<index_t> divisor_override{};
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

template <std::floating_point T>
Var<T> max_pool2d_op(const Var<T>& x, const MaxPool2dParams& p, const char* call) {
  const kernels::PoolGeometry g = pool_geometry<2>(x.shape(), p.kernel, p.stride, p.padding, p.dilation, p.ceil_mode, call);
  Tensor<T> y = Tensor<T>::empty(pool_output_shape<2>(x.shape(), g));
  auto argmax = std::make_shared<std::vector<index_t>>(static_cast<std::size_t>(y.numel()));
  kernels::max_pool_forward(g, x.value().data(), y.data(), argmax->data());
  return autograd::record(std::move(y), "max_pool2d", {&x}, [g, argmax](autograd::Node<T>& n) {
    Tensor<T> dx = Tensor<T>::empty(n.input_shape(0));
    kernels::max_pool_backward(g, n.grad.data(), argmax->data(), dx.data());
    send(n, 0, std::move(dx));
  });
}

template <std::floating_point T>
Var<T> avg_pool2d_op(const Var<T>& x, const AvgPool2dParams& p, const char* call) {
  const kernels::PoolGeometry g = pool_geometry<2>(x.shape(), p.kernel, p.stride, p.padding, ExpandingArray<2>(1),
                                                   p.ceil_mode, call);
  if (p.divisor_override)
    FEC_CHECK(*p.divisor_override != 0, ValueError, call, ": divisor_override must be non-zero");
  const kernels::AvgPoolMode mode{p.count_include_pad, p.divisor_override};
  Tensor<T> y = Tensor<T>::empty(pool_output_shape<2>(x.shape(), g));
  kernels::avg_pool_forward(g, mode, x.value().data(), y.data());
  return autograd::record(std::move(y), "avg_pool2d", {&x}, [g, mode](autograd::Node<T>& n) {
    Tensor<T> dx = Tensor<T>::empty(n.input_shape(0));
    kernels::avg_pool_backward(g, mode, n.grad.data(), dx.data());
    send(n, 0, std::move(dx));
  });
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

/// torch.nn.functional.max_pool2d on x (N,C,H,W).
template <std::floating_point T>
Var<T> max_pool2d(const Var<T>& x, const MaxPool2dParams& p) {
  return ops::detail::max_pool2d_op(x, p, "max_pool2d()");
}

/// torch.nn.functional.avg_pool2d on x (N,C,H,W).
template <std::floating_point T>
Var<T> avg_pool2d(const Var<T>& x, const AvgPool2dParams& p) {
  return ops::detail::avg_pool2d_op(x, p, "avg_pool2d()");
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
