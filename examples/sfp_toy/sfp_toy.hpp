// sfp_toy.hpp: what flow policies are for, on a 2-D toy (issue 11), as functions the program
// (sfp_toy, which draws it) and the test (tests/policy/sfp_toy_test.cpp, which checks it) share.
//
// Demonstrations go from (0, 0) to (0, 1) around an obstacle at (0, 0.5), right or left,
// x = s 0.5 sin(pi tau), y = tau, s = +1 with probability right_share (0.7). A
// FlowVelocityMLP trained on SFP's stabilised target (sfp_flow_target; sigma0 = 0.05, k = 2.5:
// the SFP authors' toy values) and streamed with FlowStream from the start plus
// N(0, sigma0^2) ends in either mode; an MSE regression of the whole chunk from a constant
// input (nothing tells the modes apart) collapses onto their mean. A rollout's mode is read
// from its mid-course x (classify(); demonstrations: +-0.487). The obstacle is only drawn: no
// trajectory is checked against it.
//
// Every random draw comes from the Generator passed in, in a fixed order (demonstrations,
// then the flow's weights, its training batches and noise, then the rollouts' starts; the
// regression from its own Generator), so a seed fixes every figure.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <span>
#include <vector>

#include "fec/nn/linear.hpp"
#include "fec/ops/loss.hpp"
#include "fec/optim/adam.hpp"
#include "fec/policy/flow_matching.hpp"
#include "fec/policy/flow_stream.hpp"
#include "fec/policy/flow_velocity.hpp"

namespace fec::examples::sfp_toy {

struct SfpToyOptions {
  index_t demos = 2000;         ///< demonstrations (>= 1)
  index_t chunk = 8;            ///< points per demonstration, start included (>= 5: mid-course is points 3, 4)
  double right_share = 0.7;     ///< probability of going right, in [0, 1]
  index_t batch = 256;          ///< chunks per Adam step (>= 1)
  int flow_steps = 3000;        ///< Adam steps of the flow (>= 0)
  int regression_steps = 1500;  ///< Adam steps of the regression baseline (>= 0)
  double lr = 2e-3;             ///< Adam's learning rate, both models (> 0)
  policy::SfpFlowOptions sfp{.sigma0 = 0.05, .k = 2.5};
  index_t steps_per_point = 4;  ///< Euler steps between two streamed points (>= 1)
  int rollouts = 500;           ///< streamed rollouts of the flow (>= 1)
};

/// The points of one trajectory, (x, y) each; chunk points, the start first.
using Trajectory = std::vector<std::array<float, 2>>;

inline void check_options(const SfpToyOptions& o, const char* call) {
  FEC_CHECK(o.demos >= 1, ValueError, call, ": demos must be >= 1, got ", o.demos);
  FEC_CHECK(o.chunk >= 5, ValueError, call, ": chunk must be >= 5 (mid-course is points 3 and 4), got ", o.chunk);
  FEC_CHECK(o.right_share >= 0 && o.right_share <= 1, ValueError, call, ": right_share must be in [0, 1], got ",
            o.right_share);
  FEC_CHECK(o.batch >= 1, ValueError, call, ": batch must be >= 1, got ", o.batch);
  FEC_CHECK(o.flow_steps >= 0, ValueError, call, ": flow_steps must be >= 0, got ", o.flow_steps);
  FEC_CHECK(o.regression_steps >= 0, ValueError, call, ": regression_steps must be >= 0, got ", o.regression_steps);
  FEC_CHECK(o.lr > 0, ValueError, call, ": lr must be > 0, got ", o.lr);
  FEC_CHECK(o.steps_per_point >= 1, ValueError, call, ": steps_per_point must be >= 1, got ", o.steps_per_point);
  FEC_CHECK(o.rollouts >= 1, ValueError, call, ": rollouts must be >= 1, got ", o.rollouts);
}

/// Demonstration chunks [demos, chunk, 2]: x = s 0.5 sin(pi tau), y = tau, tau = i / (chunk - 1);
/// s = +1 with probability right_share (one uniform draw per demonstration).
inline Tensor<float> demonstrations(const SfpToyOptions& o, Generator& gen) {
  check_options(o, "sfp_toy::demonstrations()");
  const index_t h = o.chunk;
  Tensor<float> c = Tensor<float>::empty({o.demos, h, 2});
  for (index_t n = 0; n < o.demos; ++n) {
    const double s = gen.uniform01() < o.right_share ? 1.0 : -1.0;
    for (index_t i = 0; i < h; ++i) {
      const double tau = double(i) / double(h - 1);
      c.at({n, i, 0}) = float(s * 0.5 * std::sin(std::numbers::pi * tau));
      c.at({n, i, 1}) = float(tau);
    }
  }
  return c;
}

/// Demonstration n of demonstrations() as a trajectory.
inline Trajectory demonstration(const Tensor<float>& demos, index_t n) {
  FEC_CHECK(demos.dim() == 3 && demos.size(2) == 2, ShapeError, "sfp_toy::demonstration(): expected [N, H, 2], got ",
            to_string(demos.shape()));
  FEC_CHECK(n >= 0 && n < demos.size(0), ValueError, "sfp_toy::demonstration(): index ", n, " outside 0 .. ",
            demos.size(0) - 1);
  const index_t h = demos.size(1);
  Trajectory t(static_cast<std::size_t>(h));
  for (index_t i = 0; i < h; ++i) t[static_cast<std::size_t>(i)] = {demos.at({n, i, 0}), demos.at({n, i, 1})};
  return t;
}

namespace detail {
// A batch of chunks drawn uniformly (with replacement) from the demonstrations.
inline void sample_batch(const Tensor<float>& demos, Generator& gen, Tensor<float>& chunk) {
  const index_t rows = chunk.size(0), row = demos.size(1) * 2;
  for (index_t b = 0; b < rows; ++b) {
    const index_t n = gen.integer(0, demos.size(0) - 1);
    std::copy_n(demos.data() + n * row, row, chunk.data() + b * row);
  }
}
}  // namespace detail

using FlowNet = policy::FlowVelocityMLP<float>;

/// A FlowVelocityMLP (64-64-64, no context) initialised from gen and trained flow_steps Adam
/// steps on sfp_flow_target over batches of the demonstrations.
inline FlowNet train_flow(const Tensor<float>& demos, const SfpToyOptions& o, Generator& gen) {
  check_options(o, "sfp_toy::train_flow()");
  FEC_CHECK(demos.dim() == 3 && demos.size(1) == o.chunk && demos.size(2) == 2, ShapeError,
            "sfp_toy::train_flow(): expected demonstrations [N, ", o.chunk, ", 2], got ", to_string(demos.shape()));
  FlowNet v({.dim = 2, .context_dim = 0, .hidden = {64, 64, 64}, .time_dim = 16, .time_scale = 10.0}, gen);
  optim::Adam<float> adam(nn::parameters<float>(v), {.lr = o.lr});
  Tensor<float> chunk = Tensor<float>::empty({o.batch, o.chunk, 2});
  for (int step = 0; step < o.flow_steps; ++step) {
    detail::sample_batch(demos, gen, chunk);
    const auto target = policy::sfp_flow_target(chunk, gen, o.sfp);
    adam.zero_grad();
    mse_loss(v.forward(Var<float>(target.x), target.t), Var<float>(target.velocity)).backward();
    adam.step();
  }
  return v;
}

/// `rollouts` trajectories of the flow, each streamed point by point (FlowStream, Euler,
/// steps_per_point) from (0, 0) plus N(0, sigma0^2) (two normal draws per rollout).
inline std::vector<Trajectory> flow_rollouts(const FlowNet& v, const SfpToyOptions& o, Generator& gen) {
  check_options(o, "sfp_toy::flow_rollouts()");
  NoGradGuard ng;
  policy::FlowStream<float> stream({.dim = 2, .chunk = o.chunk, .steps_per_point = o.steps_per_point});
  Tensor<float> x1 = Tensor<float>::empty({1, 2}), t1 = Tensor<float>::empty({1, 1});
  auto velocity = [&](std::span<const float> x, double t, std::span<float> out) {
    x1.data()[0] = x[0];
    x1.data()[1] = x[1];
    t1.data()[0] = float(t);
    const Tensor<float> r = v.forward(Var<float>(x1), t1).value();
    out[0] = r.data()[0];
    out[1] = r.data()[1];
  };
  std::vector<Trajectory> all;
  all.reserve(static_cast<std::size_t>(o.rollouts));
  for (int r = 0; r < o.rollouts; ++r) {
    const float start[2] = {float(gen.normal() * o.sfp.sigma0), float(gen.normal() * o.sfp.sigma0)};
    stream.begin(start);
    Trajectory t{{start[0], start[1]}};
    while (!stream.done()) {
      std::array<float, 2> p;
      stream.next(velocity, std::span<float>(p));
      t.push_back(p);
    }
    all.push_back(std::move(t));
  }
  return all;
}

/// The regression baseline: the whole chunk (chunk * 2 values) from a constant input 1,
/// Linear(1, 64) - relu - Linear(64, chunk * 2).
class ChunkRegressor : public nn::Module {
 public:
  ChunkRegressor(index_t chunk, Generator& gen)
      : l1_({.in = 1, .out = 64}, gen), l2_({.in = 64, .out = chunk * 2}, gen) {}
  /// ones [N, 1] -> chunks [N, chunk * 2].
  Var<float> forward(const Var<float>& ones) const { return l2_(relu(l1_(ones))); }
  void visit(nn::Visitor<float>& v) {
    v.module("l1", l1_);
    v.module("l2", l2_);
  }

 private:
  nn::Linear<float> l1_, l2_;
};

/// A ChunkRegressor initialised from gen and trained regression_steps Adam steps on the MSE to
/// batches of the demonstrations (drawn from gen).
inline ChunkRegressor train_regression(const Tensor<float>& demos, const SfpToyOptions& o, Generator& gen) {
  check_options(o, "sfp_toy::train_regression()");
  FEC_CHECK(demos.dim() == 3 && demos.size(1) == o.chunk && demos.size(2) == 2, ShapeError,
            "sfp_toy::train_regression(): expected demonstrations [N, ", o.chunk, ", 2], got ",
            to_string(demos.shape()));
  ChunkRegressor m(o.chunk, gen);
  optim::Adam<float> adam(nn::parameters<float>(m), {.lr = o.lr});
  const Var<float> ones(Tensor<float>::ones({o.batch, 1}));
  Tensor<float> chunk = Tensor<float>::empty({o.batch, o.chunk, 2});
  for (int step = 0; step < o.regression_steps; ++step) {
    detail::sample_batch(demos, gen, chunk);
    adam.zero_grad();
    mse_loss(m.forward(ones), Var<float>(chunk.reshape({o.batch, o.chunk * 2}))).backward();
    adam.step();
  }
  return m;
}

/// The regression policy's one trajectory (its output for the input 1).
inline Trajectory regression_trajectory(const ChunkRegressor& m, index_t chunk) {
  NoGradGuard ng;
  const Tensor<float> pred = m.forward(Var<float>(Tensor<float>::ones({1, 1}))).value();
  FEC_CHECK(pred.numel() == chunk * 2, ShapeError, "sfp_toy::regression_trajectory(): the model gives ", pred.numel(),
            " values, expected ", chunk * 2);
  Trajectory t(static_cast<std::size_t>(chunk));
  for (index_t i = 0; i < chunk; ++i) t[static_cast<std::size_t>(i)] = {pred.data()[2 * i], pred.data()[2 * i + 1]};
  return t;
}

/// Mid-course x: the mean of points 3 and 4 (demonstrations of 8 points: +-0.487).
inline double mid_x(const Trajectory& t) {
  FEC_CHECK(t.size() >= 5, ValueError, "sfp_toy::mid_x(): a trajectory of ", t.size(), " points has no points 3 and 4");
  double m = 0;
  m += 0.5 * t[3][0];
  m += 0.5 * t[4][0];
  return m;
}

/// Which side a trajectory went: right (mid-course x > 0.25), left (< -0.25) or between.
enum class Side { right, left, between };
inline Side side(const Trajectory& t) {
  const double x = mid_x(t);
  return x > 0.25 ? Side::right : x < -0.25 ? Side::left : Side::between;
}

/// Shares of trajectories per side (they sum to 1).
struct Split {
  double right = 0, left = 0, between = 0;
};
inline Split classify(const std::vector<Trajectory>& ts) {
  FEC_CHECK(!ts.empty(), ValueError, "sfp_toy::classify(): no trajectories");
  Split s;
  for (const Trajectory& t : ts) {
    const Side d = side(t);
    (d == Side::right ? s.right : d == Side::left ? s.left : s.between) += 1.0 / double(ts.size());
  }
  return s;
}

}  // namespace fec::examples::sfp_toy
