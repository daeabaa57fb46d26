// fec/policy/flow_matching.hpp: conditional flow-matching targets, generic over what the
// velocity network conditions on (REFERENCES.md section 2, "Streaming Flow Policy baseline").
//
// Rectified flow (standard conditional flow matching): x0 ~ N(0, I) noise, x1 a data point,
// t ~ U(0, 1):   x_t = (1 - t) x0 + t x1,   target v = x1 - x0.
//
// Streaming Flow Policy's stabilised form over an action chunk sigma of H points [H, D] at
// times tau_i = i / (H - 1):
//   sigma(t)     piecewise-linear through the chunk's points
//   sigma_dot(t) its slope on the segment holding t: (sigma_{i+1} - sigma_i) (H - 1)
//   eta = sigma0 exp(-k t) eps, eps ~ N(0, I);   a = sigma(t) + eta;   v = sigma_dot(t) - k eta
// At k = 0 the target is the noise-free velocity sigma_dot(t) and a is sigma(t) blurred by
// sigma0. t = 1 falls in the last segment. The loss is MSE(v_theta(a, t | ...), v).
//
// Each target has a deterministic form taking the noise and times (for tests and for callers
// with their own sampling) and a sampling form drawing them from a passed-in Generator.
#pragma once

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>

#include "fec/core/error.hpp"
#include "fec/core/random.hpp"
#include "fec/core/tensor.hpp"

namespace fec::policy {

/// A flow-matching training target: the point on the path, its time and the velocity there.
template <std::floating_point T = float>
struct FlowTarget {
  Tensor<T> x;         ///< [N, ...]: x_t (rectified flow) or a (SFP)
  Tensor<T> t;         ///< [N, 1]
  Tensor<T> velocity;  ///< [N, ...]: the regression target
};

/// SFP's stabilisation constants.
struct SfpFlowOptions {
  double sigma0 = 0.4;  ///< noise scale at t = 0 (> 0); the paper's authors 0.4, the SFP authors' robots 0.2
  double k = 10.0;      ///< decay rate of the noise (>= 0); 10 resp. 0
};

namespace detail {
template <std::floating_point T>
void check_times(const Tensor<T>& t, index_t n, const char* call) {
  FEC_CHECK(t.defined() && t.dim() == 2 && t.size(0) == n && t.size(1) == 1, ShapeError, call, ": expected t [", n,
            ", 1], got ", t.defined() ? to_string(t.shape()) : std::string("none"));
  for (index_t i = 0; i < n; ++i)
    FEC_CHECK(t.data()[i] >= 0 && t.data()[i] <= 1, ValueError, call, ": t[", i, "] = ", t.data()[i],
              " is outside [0, 1]");
}

inline void check_sfp_options(const SfpFlowOptions& o, const char* call) {
  FEC_CHECK(o.sigma0 > 0 && std::isfinite(o.sigma0), ValueError, call, ": sigma0 must be > 0, got ", o.sigma0);
  FEC_CHECK(o.k >= 0 && std::isfinite(o.k), ValueError, call, ": k must be >= 0, got ", o.k);
}

template <std::floating_point T>
Tensor<T> draw_times(index_t n, Generator& gen) {
  Tensor<T> t = Tensor<T>::empty({n, 1});
  for (index_t i = 0; i < n; ++i) t.data()[i] = static_cast<T>(gen.uniform01());
  return t;
}

template <std::floating_point T>
Tensor<T> draw_normal(const Shape& shape, Generator& gen) {
  Tensor<T> e = Tensor<T>::empty(shape);
  for (index_t i = 0; i < e.numel(); ++i) e.data()[i] = static_cast<T>(gen.normal());
  return e;
}
}  // namespace detail

/// Rectified flow with given noise x0 (data's shape) and times t [N, 1].
template <std::floating_point T>
FlowTarget<T> rectified_flow_target(const Tensor<T>& data, const Tensor<T>& noise, const Tensor<T>& t) {
  constexpr const char* call = "rectified_flow_target()";
  FEC_CHECK(data.defined() && data.dim() >= 2 && data.numel() > 0, ShapeError, call,
            ": expected data [N, ...] with N >= 1, got ", data.defined() ? to_string(data.shape()) : std::string("none"));
  FEC_CHECK(noise.defined() && noise.shape() == data.shape(), ShapeError, call, ": noise ",
            noise.defined() ? to_string(noise.shape()) : std::string("none"), " must have the data's shape ",
            to_string(data.shape()));
  const index_t n = data.size(0), row = data.numel() / n;
  detail::check_times(t, n, call);
  FlowTarget<T> out{Tensor<T>::empty(data.shape()), t.clone(), Tensor<T>::empty(data.shape())};
  for (index_t r = 0; r < n; ++r) {
    const T s = t.data()[r];
    for (index_t j = 0; j < row; ++j) {
      const index_t i = r * row + j;
      out.x.data()[i] = (T(1) - s) * noise.data()[i] + s * data.data()[i];
      out.velocity.data()[i] = data.data()[i] - noise.data()[i];
    }
  }
  return out;
}

/// Rectified flow with x0 ~ N(0, I) and t ~ U(0, 1) drawn from `gen` (noise first, then times).
template <std::floating_point T>
FlowTarget<T> rectified_flow_target(const Tensor<T>& data, Generator& gen) {
  FEC_CHECK(data.defined() && data.dim() >= 2, ShapeError, "rectified_flow_target(): expected data [N, ...], got ",
            data.defined() ? to_string(data.shape()) : std::string("none"));
  const Tensor<T> noise = detail::draw_normal<T>(data.shape(), gen);
  return rectified_flow_target(data, noise, detail::draw_times<T>(data.size(0), gen));
}

/// sigma(t) and sigma_dot(t) of chunks [N, H, D] at times t [N, 1]: two [N, D] tensors.
template <std::floating_point T>
std::pair<Tensor<T>, Tensor<T>> chunk_path(const Tensor<T>& chunks, const Tensor<T>& t) {
  constexpr const char* call = "chunk_path()";
  FEC_CHECK(chunks.defined() && chunks.dim() == 3 && chunks.size(0) >= 1 && chunks.size(2) >= 1, ShapeError, call,
            ": expected chunks [N, H, D], got ", chunks.defined() ? to_string(chunks.shape()) : std::string("none"));
  const index_t n = chunks.size(0), h = chunks.size(1), d = chunks.size(2);
  FEC_CHECK(h >= 2, ValueError, call, ": a chunk needs at least 2 points to have a velocity, got H = ", h);
  detail::check_times(t, n, call);
  Tensor<T> pos = Tensor<T>::empty({n, d}), vel = Tensor<T>::empty({n, d});
  for (index_t r = 0; r < n; ++r) {
    const double u = double(t.data()[r]) * double(h - 1);
    const index_t seg = std::min<index_t>(static_cast<index_t>(std::floor(u)), h - 2);  // t = 1: the last segment
    const double frac = u - double(seg);
    const T* p0 = chunks.data() + (r * h + seg) * d;
    const T* p1 = p0 + d;
    for (index_t j = 0; j < d; ++j) {
      pos.data()[r * d + j] = static_cast<T>(double(p0[j]) + frac * double(p1[j] - p0[j]));
      vel.data()[r * d + j] = static_cast<T>(double(p1[j] - p0[j]) * double(h - 1));
    }
  }
  return {std::move(pos), std::move(vel)};
}

/// SFP's stabilised target for chunks [N, H, D] with given eps [N, D] and times t [N, 1].
template <std::floating_point T>
FlowTarget<T> sfp_flow_target(const Tensor<T>& chunks, const Tensor<T>& eps, const Tensor<T>& t,
                              const SfpFlowOptions& opt = {}) {
  constexpr const char* call = "sfp_flow_target()";
  detail::check_sfp_options(opt, call);
  auto [pos, vel] = chunk_path(chunks, t);
  FEC_CHECK(eps.defined() && eps.shape() == pos.shape(), ShapeError, call, ": eps ",
            eps.defined() ? to_string(eps.shape()) : std::string("none"), " must be [N, D] = ", to_string(pos.shape()));
  const index_t n = pos.size(0), d = pos.size(1);
  for (index_t r = 0; r < n; ++r) {
    const double scale = opt.sigma0 * std::exp(-opt.k * double(t.data()[r]));
    for (index_t j = 0; j < d; ++j) {
      const index_t i = r * d + j;
      const double eta = scale * double(eps.data()[i]);
      pos.data()[i] = static_cast<T>(double(pos.data()[i]) + eta);
      vel.data()[i] = static_cast<T>(double(vel.data()[i]) - opt.k * eta);
    }
  }
  return {std::move(pos), t.clone(), std::move(vel)};
}

/// The same with eps ~ N(0, I) and t ~ U(0, 1) drawn from `gen` (eps first, then times).
template <std::floating_point T>
FlowTarget<T> sfp_flow_target(const Tensor<T>& chunks, Generator& gen, const SfpFlowOptions& opt = {}) {
  detail::check_sfp_options(opt, "sfp_flow_target()");
  FEC_CHECK(chunks.defined() && chunks.dim() == 3, ShapeError, "sfp_flow_target(): expected chunks [N, H, D], got ",
            chunks.defined() ? to_string(chunks.shape()) : std::string("none"));
  const Tensor<T> eps = detail::draw_normal<T>({chunks.size(0), chunks.size(2)}, gen);
  return sfp_flow_target(chunks, eps, detail::draw_times<T>(chunks.size(0), gen), opt);
}

}  // namespace fec::policy
