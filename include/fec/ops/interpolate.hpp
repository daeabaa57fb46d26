// fec/ops/interpolate.hpp: differentiable resampling, torch.nn.functional.interpolate
// without antialias: modes nearest (torch's floor(o * scale) rule), nearest_exact (torch's
// 'nearest-exact', pixel centres), linear ((N,C,L) inputs), bilinear ((N,C,H,W)) and
// trilinear ((N,C,D,H,W)), the linear ones with align_corners. The output size is `size`,
// or floor(in * scale_factor); with a scale factor the kernel uses 1 / scale_factor as its
// scale unless recompute_scale_factor is true (then in / out, as with `size`), and
// align_corners uses (in - 1) / (out - 1) whichever was given, as torch. Index rules in
// kernels/interpolate.hpp; nearest runs the nearest kernel of kernels/pool.hpp.
#pragma once

#include <cmath>
#include <memory>
#include <optional>
#include <vector>

#include "fec/kernels/interpolate.hpp"
#include "fec/kernels/pool.hpp"
#include "fec/ops/conv.hpp"
#include "fec/ops/detail.hpp"

namespace fec {

/// torch.nn.functional.interpolate's modes ('nearest-exact' is nearest_exact).
enum class InterpolateMode { nearest, nearest_exact, linear, bilinear, trilinear };

inline const char* to_string(InterpolateMode m) {
  switch (m) {
    case InterpolateMode::nearest: return "nearest";
    case InterpolateMode::nearest_exact: return "nearest_exact";
    case InterpolateMode::linear: return "linear";
    case InterpolateMode::bilinear: return "bilinear";
    case InterpolateMode::trilinear: return "trilinear";
  }
  return "?";
}

/// torch.nn.functional.interpolate's arguments: exactly one of size (output spatial sizes)
/// or scale_factor, each one value for every spatial dimension or one per dimension.
/// align_corners only with the linear modes (unset = false); recompute_scale_factor only
/// with scale_factor (unset = false).
struct InterpolateFuncOptions {
  Shape size{};
  std::vector<double> scale_factor{};
  InterpolateMode mode = InterpolateMode::nearest;
  std::optional<bool> align_corners{};
  std::optional<bool> recompute_scale_factor{};
};

namespace ops::detail {

inline bool is_linear_mode(InterpolateMode m) {
  return m == InterpolateMode::linear || m == InterpolateMode::bilinear || m == InterpolateMode::trilinear;
}

/// Output sizes per (depth, height, width) and the scale factor the kernel is given per
/// dimension (<= 0: none); validates p against x's shape as torch does.
struct InterpolateGeometry {
  kernels::PoolGeometry g;
  std::array<double, 3> scale{-1, -1, -1};
  std::size_t dims = 0;
};

inline InterpolateGeometry interpolate_geometry(const Shape& x, const InterpolateFuncOptions& p, const char* call) {
  const index_t rank = static_cast<index_t>(x.size());
  if (is_linear_mode(p.mode)) {
    const index_t want = p.mode == InterpolateMode::linear ? 3 : p.mode == InterpolateMode::bilinear ? 4 : 5;
    FEC_CHECK(rank == want, ShapeError, call, ": mode ", to_string(p.mode), " needs a rank-", want, " input ",
              spatial_layout(static_cast<std::size_t>(want - 2)), ", got ", to_string(x));
  } else {
    FEC_CHECK(rank >= 3 && rank <= 5, ShapeError, call,
              ": expected rank-3, rank-4 or rank-5 input (N,C,L), (N,C,H,W) or (N,C,D,H,W), got ", to_string(x));
    FEC_CHECK(!p.align_corners, ValueError, call, ": align_corners is only for the linear modes (linear, bilinear, ",
              "trilinear), got mode ", to_string(p.mode));
  }
  FEC_CHECK(p.size.empty() != p.scale_factor.empty(), ValueError, call, ": give exactly one of size and scale_factor");
  FEC_CHECK(!(p.recompute_scale_factor.value_or(false) && !p.size.empty()), ValueError, call,
            ": recompute_scale_factor is only meaningful with scale_factor, not with an explicit size");
  InterpolateGeometry r;
  r.dims = static_cast<std::size_t>(rank) - 2;
  const std::size_t d = r.dims;
  const std::size_t given = p.size.empty() ? p.scale_factor.size() : p.size.size();
  FEC_CHECK(given == 1 || given == d, ValueError, call, ": expected 1 or ", d, " ",
            p.size.empty() ? "scale factors" : "sizes", " for input ", to_string(x), ", got ", given);
  const bool recompute = p.recompute_scale_factor.value_or(false);
  r.g.planes = x[0] * x[1];
  for (std::size_t i = 0; i < d; ++i) {
    const std::size_t k = given == 1 ? 0 : i, at = 3 - d + i;
    const index_t in = x[2 + i];
    FEC_CHECK(in >= 1, ShapeError, call, ": input ", to_string(x), " has an empty spatial dimension");
    index_t out = 0;
    if (p.size.empty()) {
      const double s = p.scale_factor[k];
      FEC_CHECK(s > 0 && std::isfinite(s), ValueError, call, ": scale factors must be > 0, got ", s);
      out = static_cast<index_t>(std::floor(static_cast<double>(in) * s));
      if (!recompute) r.scale[at] = s;
    } else {
      out = p.size[k];
      FEC_CHECK(out >= 1, ValueError, call, ": sizes must be >= 1, got ", out);
    }
    FEC_CHECK(out >= 1, ShapeError, call, ": input ", to_string(x), " gives an empty output");
    r.g.in[at] = in;
    r.g.out[at] = out;
  }
  return r;
}

template <std::floating_point T>
Var<T> interpolate_op(const Var<T>& x, const InterpolateFuncOptions& p, const char* call) {
  const InterpolateGeometry ig = interpolate_geometry(x.shape(), p, call);
  const kernels::PoolGeometry& g = ig.g;
  Shape out{x.shape()[0], x.shape()[1]};
  for (std::size_t i = 3 - ig.dims; i < 3; ++i) out.push_back(g.out[i]);
  Tensor<T> y = Tensor<T>::empty(out);
  if (!is_linear_mode(p.mode)) {
    kernels::NearestMaps maps;
    for (int i = 0; i < 3; ++i)
      maps.source[i] = p.mode == InterpolateMode::nearest
                           ? kernels::nearest_source_indices(g.in[i], g.out[i], ig.scale[i])
                           : kernels::nearest_exact_source_indices(g.in[i], g.out[i], ig.scale[i]);
    kernels::upsample_nearest_forward(g, maps, x.value().data(), y.data());
    auto shared = std::make_shared<const kernels::NearestMaps>(std::move(maps));
    return autograd::record(std::move(y), "interpolate", {&x}, [g, shared](autograd::Node<T>& n) {
      Tensor<T> dx = Tensor<T>::empty(n.input_shape(0));
      kernels::upsample_nearest_backward(g, *shared, n.grad.data(), dx.data());
      send(n, 0, std::move(dx));
    });
  }
  auto maps = std::make_shared<kernels::LinearMaps<T>>();
  const bool align = p.align_corners.value_or(false);
  for (int i = 0; i < 3; ++i) {
    if (i < static_cast<int>(3 - ig.dims)) kernels::identity_taps(*maps, i);
    else kernels::linear_taps(*maps, i, g.in[i], g.out[i], align, ig.scale[i]);
  }
  kernels::linear_interpolate_forward(g, *maps, x.value().data(), y.data());
  std::shared_ptr<const kernels::LinearMaps<T>> shared = std::move(maps);
  return autograd::record(std::move(y), "interpolate", {&x}, [g, shared](autograd::Node<T>& n) {
    Tensor<T> dx = Tensor<T>::empty(n.input_shape(0));
    kernels::linear_interpolate_backward(g, *shared, n.grad.data(), dx.data());
    send(n, 0, std::move(dx));
  });
}

}  // namespace ops::detail

/// torch.nn.functional.interpolate(x, size or scale_factor, mode, align_corners,
/// recompute_scale_factor); x (N,C,L), (N,C,H,W) or (N,C,D,H,W) as the mode allows.
template <std::floating_point T>
Var<T> interpolate(const Var<T>& x, const InterpolateFuncOptions& p) {
  return ops::detail::interpolate_op(x, p, "interpolate()");
}

}  // namespace fec
