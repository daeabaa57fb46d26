// fec/policy/flow_stream.hpp: streaming integration of a flow dx/dt = v(x, t) over one action
// chunk, point by point (Streaming Flow Policy's inference; REFERENCES.md section 2).
//
// A chunk of H points sits at times tau_i = i / (H - 1); x(0) is the start (SFP: the previous
// chunk's last action, or the current pose, plus N(0, sigma0^2)). next() integrates from
// tau_i to tau_{i+1} in `steps_per_point` steps of the chosen method and hands out x(tau_{i+1})
// at once, so a controller can execute it before the rest of the chunk exists; after H - 1
// calls the chunk is done. Methods, with h the step and v the velocity callable:
//   euler  x += h v(x, t)
//   heun   k1 = v(x, t), k2 = v(x + h k1, t + h), x += h (k1 + k2) / 2
//   rk4    the classical fourth-order Runge-Kutta step
// The velocity is any callable `void(std::span<const T> x, double t, std::span<T> v)`; the
// stream keeps its stage buffers, so next() allocates nothing (the callable may).
#pragma once

#include <algorithm>
#include <cmath>
#include <span>
#include <string_view>
#include <vector>

#include "fec/core/error.hpp"

namespace fec::policy {

enum class FlowIntegrator { euler, heun, rk4 };

inline std::string_view to_string(FlowIntegrator m) {
  switch (m) {
    case FlowIntegrator::euler: return "euler";
    case FlowIntegrator::heun: return "heun";
    case FlowIntegrator::rk4: return "rk4";
  }
  return "?";
}

struct FlowStreamOptions {
  index_t dim = 7;                 ///< size of one action
  index_t chunk = 8;               ///< H: points of a chunk, the first being the start (>= 2)
  index_t steps_per_point = 1;     ///< integration steps between two chunk points (>= 1)
  FlowIntegrator method = FlowIntegrator::euler;
};

template <std::floating_point T = float>
class FlowStream {
 public:
  using Options = FlowStreamOptions;

  explicit FlowStream(const Options& o) : o_(o) {
    constexpr const char* call = "FlowStream()";
    FEC_CHECK(o.dim >= 1, ValueError, call, ": dim must be >= 1, got ", o.dim);
    FEC_CHECK(o.chunk >= 2, ValueError, call, ": a chunk needs at least 2 points (the start and one action), got ",
              o.chunk);
    FEC_CHECK(o.steps_per_point >= 1, ValueError, call, ": steps_per_point must be >= 1, got ", o.steps_per_point);
    const std::size_t d = static_cast<std::size_t>(o.dim);
    x_.assign(d, T(0));
    for (auto& k : k_) k.assign(d, T(0));
    tmp_.assign(d, T(0));
  }

  const Options& options() const { return o_; }
  /// Points handed out since begin() (0 .. chunk - 1).
  index_t position() const { return point_; }
  bool done() const { return point_ >= o_.chunk - 1; }
  /// The current point x(tau_position).
  std::span<const T> current() const { return x_; }

  /// Starts a chunk at x(0) = start.
  void begin(std::span<const T> start) {
    FEC_CHECK(static_cast<index_t>(start.size()) == o_.dim, ShapeError, "FlowStream::begin(): expected ", o_.dim,
              " values, got ", start.size());
    for (std::size_t i = 0; i < start.size(); ++i)
      FEC_CHECK(std::isfinite(start[i]), ValueError, "FlowStream::begin(): start[", i, "] is ", start[i]);
    std::copy(start.begin(), start.end(), x_.begin());
    point_ = 0;
  }

  /// Integrates to the next chunk point and writes it into `out` (dim values). The chunk must
  /// not be done; a non-finite velocity throws and leaves the stream where it was.
  template <class Velocity>
  void next(Velocity&& v, std::span<T> out) {
    FEC_CHECK(!done(), Error, "FlowStream::next(): the chunk is done (", o_.chunk - 1, " points); call begin()");
    FEC_CHECK(static_cast<index_t>(out.size()) == o_.dim, ShapeError, "FlowStream::next(): expected an output of ",
              o_.dim, " values, got ", out.size());
    const double h = 1.0 / double((o_.chunk - 1) * o_.steps_per_point);
    std::copy(x_.begin(), x_.end(), out.begin());  // integrate in `out`, commit at the end
    double t = double(point_) / double(o_.chunk - 1);
    for (index_t s = 0; s < o_.steps_per_point; ++s, t += h) step(v, out, t, h);
    for (std::size_t i = 0; i < out.size(); ++i)
      FEC_CHECK(std::isfinite(out[i]), ValueError, "FlowStream::next(): the velocity made x[", i, "] = ", out[i],
                " at point ", point_ + 1);
    std::copy(out.begin(), out.end(), x_.begin());
    ++point_;
  }

 private:
  // One step of the method from (x, t) with step h, in place.
  template <class Velocity>
  void step(Velocity& v, std::span<T> x, double t, double h) {
    const std::size_t d = x.size();
    auto eval = [&](std::span<const T> at, double time, std::vector<T>& k) { v(at, time, std::span<T>(k)); };
    switch (o_.method) {
      case FlowIntegrator::euler:
        eval(x, t, k_[0]);
        for (std::size_t i = 0; i < d; ++i) x[i] = static_cast<T>(x[i] + h * k_[0][i]);
        break;
      case FlowIntegrator::heun:
        eval(x, t, k_[0]);
        for (std::size_t i = 0; i < d; ++i) tmp_[i] = static_cast<T>(x[i] + h * k_[0][i]);
        eval(tmp_, t + h, k_[1]);
        for (std::size_t i = 0; i < d; ++i) x[i] = static_cast<T>(x[i] + h * 0.5 * (k_[0][i] + k_[1][i]));
        break;
      case FlowIntegrator::rk4:
        eval(x, t, k_[0]);
        for (std::size_t i = 0; i < d; ++i) tmp_[i] = static_cast<T>(x[i] + 0.5 * h * k_[0][i]);
        eval(tmp_, t + 0.5 * h, k_[1]);
        for (std::size_t i = 0; i < d; ++i) tmp_[i] = static_cast<T>(x[i] + 0.5 * h * k_[1][i]);
        eval(tmp_, t + 0.5 * h, k_[2]);
        for (std::size_t i = 0; i < d; ++i) tmp_[i] = static_cast<T>(x[i] + h * k_[2][i]);
        eval(tmp_, t + h, k_[3]);
        for (std::size_t i = 0; i < d; ++i)
          x[i] = static_cast<T>(x[i] + h / 6.0 * (k_[0][i] + 2.0 * k_[1][i] + 2.0 * k_[2][i] + k_[3][i]));
        break;
    }
  }

  Options o_;
  std::vector<T> x_, tmp_;
  std::vector<T> k_[4];
  index_t point_ = 0;
};

}  // namespace fec::policy
