// fec/policy/flow_velocity.hpp: a velocity network v_theta(x, t | c) for flow-matching
// policies: a FiLM-conditioned MLP (Perez et al. 2018) with a sinusoidal embedding of t.
//
//   e_t = sinusoid(time_scale * t) [N, time_dim]      (nn::timestep_embedding's layout)
//   z   = [c, e_t]                                      (c: observation / future / task context)
//   h   = x; per hidden layer: [gamma, beta] = P_i(z), h = relu((1 + gamma) Linear(h) + beta)
//   v   = Linear(h) [N, dim]
// The modulation is 1 + gamma (not gamma, as in nn::FiLM alone) so that a freshly
// initialised layer, whose P_i gives small gamma, passes its input on instead of zeroing it.
// State names: layers.{i}.linear.*, layers.{i}.film.proj.* (P_i), out.*.
#pragma once

#include <string>
#include <vector>

#include "fec/nn/embedding.hpp"
#include "fec/nn/film.hpp"
#include "fec/nn/linear.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/shape.hpp"

namespace fec::policy {

namespace detail {

/// The checks every velocity network's forward() makes of t [N, 1] and its context.
template <std::floating_point T>
void check_time_and_context(const Tensor<T>& t, const Var<T>& context, index_t n, index_t context_dim,
                            const char* call) {
  FEC_CHECK(t.defined() && t.shape() == Shape({n, 1}), ShapeError, call, ": expected t [", n, ", 1], got ",
            t.defined() ? to_string(t.shape()) : std::string("none"));
  if (context_dim > 0) {
    FEC_CHECK(context.defined() && context.shape() == Shape({n, context_dim}), ShapeError, call,
              ": expected context [", n, ", ", context_dim, "], got ",
              context.defined() ? to_string(context.shape()) : std::string("none"));
  } else {
    FEC_CHECK(!context.defined(), ShapeError, call, ": this network takes no context (context_dim = 0), got ",
              to_string(context.shape()));
  }
}

/// sinusoid(time_scale * t) [N, time_dim] (nn::timestep_embedding's layout) of t [N, 1].
template <std::floating_point T>
Tensor<T> time_embedding(const Tensor<T>& t, double time_scale, index_t time_dim) {
  const index_t n = t.size(0);
  Tensor<T> scaled = Tensor<T>::empty({n});
  for (index_t i = 0; i < n; ++i) scaled.data()[i] = static_cast<T>(t.data()[i] * time_scale);
  return timestep_embedding(scaled, time_dim);
}

}  // namespace detail

struct FlowVelocityMLPOptions {
  index_t dim = 6;             ///< size of x and v (e.g. the arm values of an action)
  index_t context_dim = 0;     ///< size of c (0: unconditional)
  std::vector<index_t> hidden{256, 256, 256};
  index_t time_dim = 32;       ///< sinusoidal embedding of t (even, >= 2)
  double time_scale = 100.0;   ///< t in [0, 1] is scaled by this before the sinusoid
};

template <std::floating_point T = float>
class FlowVelocityMLP : public nn::Module {
 public:
  using Options = FlowVelocityMLPOptions;

  FlowVelocityMLP() = default;
  FlowVelocityMLP(const Options& o, Generator& gen) : o_(o) {
    constexpr const char* call = "FlowVelocityMLP()";
    FEC_CHECK(o.dim >= 1 && o.context_dim >= 0, ValueError, call, ": dim must be >= 1 and context_dim >= 0, got ",
              o.dim, " and ", o.context_dim);
    FEC_CHECK(!o.hidden.empty(), ValueError, call, ": hidden must name at least one layer");
    FEC_CHECK(o.time_dim >= 2 && o.time_dim % 2 == 0, ValueError, call, ": time_dim must be even and >= 2, got ",
              o.time_dim);
    FEC_CHECK(o.time_scale > 0, ValueError, call, ": time_scale must be > 0, got ", o.time_scale);
    index_t in = o.dim;
    for (index_t w : o.hidden) {
      FEC_CHECK(w >= 1, ValueError, call, ": hidden widths must be >= 1, got ", w);
      linears_.emplace_back(nn::LinearOptions{.in = in, .out = w}, gen);
      films_.emplace_back(nn::FiLMOptions{.cond_dim = o.context_dim + o.time_dim, .channels = w}, gen);
      in = w;
    }
    out_ = nn::Linear<T>({.in = in, .out = o.dim}, gen);
  }

  const Options& options() const { return o_; }

  /// x [N, dim], t [N, 1] in [0, 1], context [N, context_dim] (undefined when 0) -> v [N, dim].
  Var<T> forward(const Var<T>& x, const Tensor<T>& t, const Var<T>& context = {}) const {
    constexpr const char* call = "FlowVelocityMLP::forward()";
    FEC_CHECK(x.dim() == 2 && x.size(1) == o_.dim, ShapeError, call, ": expected x [N, ", o_.dim, "], got ",
              to_string(x.shape()));
    const index_t n = x.size(0);
    detail::check_time_and_context(t, context, n, o_.context_dim, call);
    const Var<T> e_t(detail::time_embedding(t, o_.time_scale, o_.time_dim));
    const Var<T> z = o_.context_dim > 0 ? concat<T>({context, e_t}, 1) : e_t;
    Var<T> h = x;
    for (std::size_t i = 0; i < linears_.size(); ++i) {
      const index_t w = linears_[i].options().out;
      const Var<T> gb = films_[i].proj()(z);
      h = relu(film(linears_[i](h), slice(gb, 1, 0, w) + T(1), slice(gb, 1, w, 2 * w)));
    }
    return out_(h);
  }

  void visit(nn::Visitor<T>& v) {
    for (std::size_t i = 0; i < linears_.size(); ++i) {
      v.module("layers." + std::to_string(i) + ".linear", linears_[i]);
      v.module("layers." + std::to_string(i) + ".film", films_[i]);
    }
    v.module("out", out_);
  }

 private:
  Options o_;
  std::vector<nn::Linear<T>> linears_;
  std::vector<nn::FiLM<T>> films_;
  nn::Linear<T> out_;
};

}  // namespace fec::policy
