// fec/ops/upsample.hpp: differentiable nearest-neighbour resampling,
// torch.nn.functional.interpolate(mode="nearest") for (N,C,L), (N,C,H,W) and (N,C,T,H,W):
// a scale factor per spatial dimension (output = floor(in * scale); the video U-Net
// upsamples NCTHW over H and W with {1, 2, 2}, or over T too with {2, 2, 2}) or an
// explicit output size. Source index rule in kernels/pool.hpp.
#pragma once

#include <memory>
#include <vector>

#include "fec/kernels/pool.hpp"
#include "fec/ops/conv.hpp"
#include "fec/ops/detail.hpp"

namespace fec {

/// Exactly one of size (output spatial sizes) or scale_factor; each holds one value for
/// every spatial dimension or one per dimension.
struct UpsampleParams {
  Shape size{};
  std::vector<double> scale_factor{};
};

namespace ops::detail {

template <std::floating_point T>
Var<T> upsample_nearest_op(const Var<T>& x, const UpsampleParams& p, const char* call) {
  FEC_CHECK(x.dim() >= 3 && x.dim() <= 5, ShapeError, call,
            ": expected rank-3, rank-4 or rank-5 input (N,C,L), (N,C,H,W) or (N,C,D,H,W), got ", to_string(x.shape()));
  const std::size_t d = static_cast<std::size_t>(x.dim()) - 2;
  FEC_CHECK(p.size.empty() != p.scale_factor.empty(), ValueError, call,
            ": give exactly one of size and scale_factor");
  const std::size_t given = p.size.empty() ? p.scale_factor.size() : p.size.size();
  FEC_CHECK(given == 1 || given == d, ValueError, call, ": expected 1 or ", d, " ",
            p.size.empty() ? "scale factors" : "sizes", " for input ", to_string(x.shape()), ", got ", given);
  kernels::PoolGeometry g;
  g.planes = x.shape()[0] * x.shape()[1];
  kernels::NearestMaps maps;
  Shape out{x.shape()[0], x.shape()[1]};
  for (std::size_t i = 0; i < 3; ++i) {
    if (i < 3 - d) {
      maps.source[i] = {0};
      continue;
    }
    const std::size_t k = given == 1 ? 0 : i - (3 - d);
    const index_t in = x.shape()[2 + i - (3 - d)];
    double scale = -1;
    index_t o = 0;
    if (p.size.empty()) {
      scale = p.scale_factor[k];
      FEC_CHECK(scale > 0, ValueError, call, ": scale factors must be > 0, got ", scale);
      o = static_cast<index_t>(static_cast<double>(in) * scale);
    } else {
      o = p.size[k];
    }
    FEC_CHECK(o >= 1 && in >= 1, ShapeError, call, ": input ", to_string(x.shape()), " gives an empty output");
    g.in[i] = in;
    g.out[i] = o;
    out.push_back(o);
    maps.source[i] = kernels::nearest_source_indices(in, o, scale);
  }
  Tensor<T> y = Tensor<T>::empty(out);
  kernels::upsample_nearest_forward(g, maps, x.value().data(), y.data());
  auto shared = std::make_shared<const kernels::NearestMaps>(std::move(maps));
  return autograd::record(std::move(y), "upsample_nearest", {&x}, [g, shared](autograd::Node<T>& n) {
    Tensor<T> dx = Tensor<T>::empty(n.input_shape(0));
    kernels::upsample_nearest_backward(g, *shared, n.grad.data(), dx.data());
    send(n, 0, std::move(dx));
  });
}

}  // namespace ops::detail

/// torch.nn.functional.interpolate(x, size or scale_factor, mode="nearest").
template <std::floating_point T>
Var<T> upsample_nearest(const Var<T>& x, const UpsampleParams& p) {
  return ops::detail::upsample_nearest_op(x, p, "upsample_nearest()");
}

}  // namespace fec
